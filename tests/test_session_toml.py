"""session_toml is the inverse of load_session: any Session that load_session can return comes back equal."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pointdata.session import (
    Calibration,
    CameraIntrinsics,
    QualityConfig,
    RigidTransform,
    Session,
    SyncConfig,
    load_session,
    session_toml,
)
from pointdata.sources.c3d import C3dSourceConfig
from pointdata.sources.mcap import McapSourceConfig
from pointdata.sources.motive import MotiveSourceConfig
from pointdata.sources.rosbag1 import Rosbag1SourceConfig
from pointdata.sources.topics import TIME_SOURCES

# any unicode text but lone surrogates (not encodable as UTF-8, so not in any file); quotes, backslashes,
# newlines, control characters and emoji included
AWKWARD = ['P"01', "a\\b", "\\", '"', "'", "x\ny", "tab\there", "é☃😀", "\x00\x7f", "#not a comment", "[x]", '"""']
text = st.one_of(st.sampled_from(AWKWARD), st.text(st.characters(exclude_categories=["Cs"]), max_size=12))
name_text = st.one_of(st.sampled_from(AWKWARD), st.text(st.characters(exclude_categories=["Cs"]), min_size=1,
                                                         max_size=12)).filter(lambda s: s.strip() != "")
session_name = st.from_regex(r"\A[A-Za-z0-9][A-Za-z0-9._-]{0,10}\Z")
finite = st.floats(allow_nan=False, allow_infinity=False, min_value=-1e6, max_value=1e6)
positive = st.floats(min_value=1e-6, max_value=1e6, allow_nan=False, allow_infinity=False)


def _unit(n: int):
    """A unit vector as load_session returns it (the loader's normalisation applied once)."""
    vec = st.lists(st.floats(-10, 10, allow_nan=False), min_size=n, max_size=n).filter(
        lambda v: np.linalg.norm(v) > 0.1)
    return vec.map(lambda v: tuple(float(x) / float(np.linalg.norm(v)) for x in v))


@st.composite
def sync_configs(draw) -> SyncConfig:
    latency_auto, offset_auto = draw(st.booleans()), draw(st.booleans())
    drift_auto = (latency_auto or offset_auto) and draw(st.booleans())
    search = draw(st.none() | st.tuples(finite, positive).map(lambda t: (t[0], t[0] + t[1])).filter(
        lambda t: t[1] > t[0]))
    return SyncConfig(
        clock_offset_s=0.0 if offset_auto else draw(finite),
        latency_s=0.0 if latency_auto else draw(finite),
        max_gap_s=draw(positive),
        latency_auto=latency_auto, clock_offset_auto=offset_auto,
        clock_drift_ppm=0.0 if drift_auto else draw(st.just(0.0) | finite),
        drift_auto=drift_auto, search_s=search)


qualities = st.builds(
    QualityConfig,
    max_angular_speed_deg_s=st.none() | positive, max_speed_m_s=st.none() | positive,
    max_mocap_error_m=st.none() | positive, require_in_view=st.booleans(), require_in_range=st.booleans(),
    quasi_static_deg_s=positive, quasi_static_m_s=positive)


@st.composite
def topic_sources(draw, cls):
    kw = {k: draw(text) for k in ("path", "image_topic", "camera_pose_topic", "finger_pose_topic")}
    for body in ("camera", "finger"):
        if draw(st.booleans()):
            kw[f"{body}_parent_frame"], kw[f"{body}_child_frame"] = draw(text), draw(text)
    return cls(**kw, time_source=draw(st.sampled_from(TIME_SOURCES)))


@st.composite
def body_sources(draw, cls, file_key: str):
    kw = {file_key: draw(text), "video": draw(text), "frame_times": draw(st.none() | text)}
    for body in ("camera", "finger"):
        if draw(st.booleans()):
            kw[f"{body}_body"] = draw(text)
        else:
            markers = draw(st.lists(name_text, min_size=3, max_size=5, unique=True))
            kw[f"{body}_markers"] = tuple(markers)
            kw[f"{body}_marker_positions_m"] = draw(st.none() | st.lists(
                st.tuples(finite, finite, finite), min_size=len(markers), max_size=len(markers)).map(tuple))
    return cls(**kw)


sources = st.one_of(topic_sources(McapSourceConfig), topic_sources(Rosbag1SourceConfig),
                    body_sources(MotiveSourceConfig, "csv"), body_sources(C3dSourceConfig, "c3d"))


@st.composite
def sessions(draw) -> Session:
    camera = CameraIntrinsics(
        width=draw(st.integers(1, 10_000)), height=draw(st.integers(1, 10_000)), fx=draw(positive),
        fy=draw(positive), cx=draw(finite), cy=draw(finite),
        distortion=tuple(draw(st.sampled_from([4, 5, 8, 12, 14]).flatmap(
            lambda n: st.lists(finite, min_size=n, max_size=n)))))
    calibration = Calibration(draw(st.tuples(finite, finite, finite)), draw(_unit(3)),
                              RigidTransform(draw(st.tuples(finite, finite, finite)), draw(_unit(4))))
    return Session(name=draw(session_name), participant=draw(name_text), environment=draw(name_text),
                   tags=tuple(draw(st.lists(text, max_size=3))), camera=camera, calibration=calibration,
                   sync=draw(sync_configs()), source=draw(sources), directory=Path("."), quality=draw(qualities))


def _reload(s: Session) -> Session:
    with tempfile.TemporaryDirectory() as d:
        (Path(d) / "session.toml").write_text(session_toml(s), encoding="utf-8")
        return load_session(d)


@settings(max_examples=150, deadline=None)
@given(sessions())
def test_session_toml_is_the_inverse_of_load_session(s):
    back = _reload(s)
    assert back == s
    assert _reload(back) == back


@pytest.mark.parametrize("participant", ['P"01', "P\\01", "P\n01", "Pé☃"])
def test_awkward_participant_from_synth_loads(tmp_path, participant):
    """`pointdata synth --participant 'P"01'` wrote a session.toml that load_session rejected."""
    from pointdata.synth import SynthConfig, synthesize

    s = synthesize(tmp_path / "s", SynthConfig(seconds=0.2, participant=participant))
    assert load_session(tmp_path / "s").participant == participant == s.participant


def test_the_round_trip_covers_every_registered_kind():
    """A new format module registers itself; this fails until its config is drawn above too."""
    from pointdata.sources import session_kinds

    drawn = {McapSourceConfig.kind, Rosbag1SourceConfig.kind, MotiveSourceConfig.kind, C3dSourceConfig.kind}
    assert drawn == set(session_kinds())

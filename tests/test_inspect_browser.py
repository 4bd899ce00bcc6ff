"""What a person sees: `pointdata inspect --serve`'s web viewer, loaded in headless Chromium, screenshotted.

Runs where Chromium is installed (Debian: ``apt-get install chromium``; ``./run.sh test`` installs it
when it runs as root with apt), else skips and says why. About a minute: the viewer draws the
camera image ~45 s after loading on a CPU renderer (SwiftShader). ``-m "not browser"`` leaves it out.

``POINTDATA_DOCS_SCREENSHOTS=1`` also writes the screenshot to docs/images/inspect-default-layout.png
(the one docs/inspect.md shows).
"""

from __future__ import annotations

import os
import socket
import time
import urllib.request
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest

from tests.browser import Browser, find_chromium
from tests.factories import make_dataset

DOCS_SHOT = Path(__file__).resolve().parents[1] / "docs" / "images" / "inspect-default-layout.png"
DRAW_TIMEOUT_S = 100  # the image appears after ~45 s on 2 cores; give up (fail) after this

pytestmark = pytest.mark.browser


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _magenta(img_bgr: np.ndarray) -> np.ndarray:
    """Pixels the arm overlay makes: opaque magenta at 0.55 over an image (not over the dark viewer)."""
    b, g, r = (img_bgr[..., i].astype(int) for i in range(3))
    return (r > 170) & (b > 170) & (g < 120)


def _arm_masks(ds: Path) -> pd.DataFrame:
    """A thick arm-like stroke ending at each frame's labelled fingertip, as the S mask of every frame."""
    s = pd.read_parquet(ds / "samples.parquet")
    h, w = int(s.height.iloc[0]), int(s.width.iloc[0])
    uv = (w * 0.55, h * 0.5)
    for i, row in s.sort_values("frame_index").iterrows():
        if row.label_ok:
            uv = (row.u_px, row.v_px)
        m = np.zeros((h, w), np.uint8)
        tip = (int(uv[0]), int(uv[1]))
        cv2.line(m, tip, (tip[0] - int(0.25 * w), tip[1] - int(0.2 * h)), 255, thickness=max(8, w // 12))
        rel = f"masks/{row.session}/{row.frame_index:06d}.png"
        (ds / rel).parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(ds / rel), m)
        s.loc[i, "mask"] = rel
    s.to_parquet(ds / "samples.parquet")
    return s


def _drawn(png: bytes, source_magenta: int) -> tuple[bool, str]:
    """The camera panel shows the image with the overlay: magenta over a textured image, not a blank panel."""
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    m = _magenta(img)
    n = int(m.sum())
    if n < max(400, 5 * source_magenta):
        return False, f"{n} overlay-coloured pixels (the image itself has {source_magenta})"
    ys, xs = np.nonzero(m)
    y0, y1, x0, x1 = ys.min(), ys.max(), xs.min(), xs.max()
    dy, dx = y1 - y0 + 1, x1 - x0 + 1
    box = img[max(0, y0 - dy):y1 + dy, max(0, x0 - dx):x1 + dx]
    rest = box[~_magenta(box)]
    colours = len({tuple(c) for c in (rest // 32).reshape(-1, 3)})
    if colours < 20 or rest.std() < 20:
        return False, f"around the overlay the panel is flat ({colours} colours, std {rest.std():.1f}): no image"
    return True, f"{n} overlay pixels, {colours} colours around them"


def test_served_viewer_shows_the_image_and_the_mask_overlay(tmp_path):
    exe = find_chromium()
    if exe is None:
        pytest.skip("Chromium is not installed (Debian: apt-get install chromium): the screenshot test "
                    "needs a real browser to look at the served viewer")
    from pointdata.inspect import FrameSelection, inspect_dataset, open_viewer, stop_viewer, web_url

    ds = make_dataset(tmp_path, {"demo-P01": {"seconds": 1.0, "participant": "P01", "tags": ("sunlight",)}})
    samples = _arm_masks(ds)
    rrd = tmp_path / "demo-P01.rrd"
    inspect_dataset(ds, session="demo-P01", out=rrd, floor_height_m=1.2, selection=FrameSelection())
    last = samples.sort_values("frame_index").iloc[-1]
    source_magenta = int(_magenta(cv2.imread(str(ds / last["image"]))).sum())

    web, grpc = _free_port(), _free_port()
    server = open_viewer(rrd, "serve", web_port=web, grpc_port=grpc, wait=False)  # as `inspect --serve` does
    try:
        url = web_url(web, grpc)
        for _ in range(100):  # the page is served within a few seconds
            try:
                urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=1).read(1)
                break
            except OSError:
                time.sleep(0.2)
        with Browser(exe) as browser:
            browser.page("Network.enable")
            browser.page("Page.navigate", url=url)
            t0, ok, why, png = time.monotonic(), False, "", b""
            time.sleep(20)  # nothing is drawn before this on 2 CPU cores
            while time.monotonic() - t0 < DRAW_TIMEOUT_S:
                png = browser.screenshot()
                ok, why = _drawn(png, source_magenta)
                if ok:
                    break
                time.sleep(4)
            if ok and os.environ.get("POINTDATA_DOCS_SCREENSHOTS") == "1":
                time.sleep(15)  # for the docs: let the plots finish drawing too
                png = browser.screenshot()
            (tmp_path / "viewer.png").write_bytes(png)
            outside = sorted({u.split("/")[2] for u in browser.requested_urls() if not u.startswith(
                ("http://127.0.0.1", "data:", "blob:", "about:"))})
        assert ok, f"after {time.monotonic() - t0:.0f} s: {why} (screenshot: {tmp_path / 'viewer.png'})"
        # the page the printed address opens loaded the data: the data proxy was asked for it
        assert f"http://127.0.0.1:{grpc}" in " ".join(browser.requested_urls())
        print(f"drawn after {time.monotonic() - t0:.0f} s: {why}; outside hosts the viewer tried "
              f"(unreachable here): {', '.join(outside) or 'none'}")
        if os.environ.get("POINTDATA_DOCS_SCREENSHOTS") == "1":
            DOCS_SHOT.parent.mkdir(parents=True, exist_ok=True)
            DOCS_SHOT.write_bytes(png)
    finally:
        stop_viewer(server)
    assert server.poll() is not None

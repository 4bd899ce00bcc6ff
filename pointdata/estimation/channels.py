"""The estimation input: C = I (3) + D (3) + B (1) from the stored files (paper, "Pointing Estimation").

- I: the stored image (RGB).
- D: the stored depth (``pointdata depth``) rendered as RGB: inverse depth min-max normalised per
  image (near = bright), through the inferno colour map (as MiDaS's run.py writes its depth PNGs);
  pixels without depth are black. ImageNet mean/std normalised like I.
- B: the binary arm mask, ``mask = "predicted"`` (``pointdata predict-masks``: what PointingNet-S
  predicts, the paper's B) or ``"annotated"`` (the S label); the stored 0 / 255 mask / 255.

Channel order: I, D, B for whichever the recipe's ``inputs`` turns on (``I``, ``I+D``, ``I+B``, ``C``).
:func:`load_arrays` gives the task contract's ``image`` (uint8 BGR) and ``planes`` as stored (the 16-bit depth
map, the 0 / 255 mask); the engine's loader (pointdata.train.data) crops, resizes (depth: nearest) and
flips (``hflip``) them together with the image and batches them; :func:`input_channels` renders D and B
from the batch on the device (the per-pixel work), and the photometric augmentations (``color_jitter``,
``blur``, ``cutout``) act on I only, on the batch, before it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pandas as pd

from ..depth import INFERNO_RGB, depth_to_u8
from ..depth.providers import DepthError
from ..errors import PointdataError

INPUTS = {"I": (False, False), "I+D": (True, False), "I+B": (False, True), "C": (True, True)}
MEAN = np.array([0.485, 0.456, 0.406], np.float32)
STD = np.array([0.229, 0.224, 0.225], np.float32)


class ChannelError(PointdataError):
    """The estimation input cannot be built from the dataset as the recipe asks."""


def parse_inputs(inputs: str) -> tuple[bool, bool]:
    """(uses D, uses B) of ``inputs``."""
    if inputs not in INPUTS:
        raise ChannelError(f"unknown inputs {inputs!r}; use one of {', '.join(INPUTS)}", item="task.inputs")
    return INPUTS[inputs]


def channel_count(inputs: str) -> int:
    d, b = parse_inputs(inputs)
    return 3 + 3 * d + b


def mask_column(mask: str) -> str:
    if mask not in ("predicted", "annotated"):
        raise ChannelError(f"mask must be 'predicted' or 'annotated', not {mask!r}", item="task.mask")
    return "mask_predicted" if mask == "predicted" else "mask"


def missing_reasons(frame: pd.DataFrame, inputs: str, mask: str, dataset: str | Path = "DATASET") -> pd.Series:
    """Per sample, why its input cannot be built (None when it can): a missing depth or mask, with the command
    that makes it."""
    use_d, use_b = parse_inputs(inputs)
    col = mask_column(mask)
    out = pd.Series([None] * len(frame), index=frame.index, dtype=object)
    if use_b:
        has = frame[col].notna() if col in frame else pd.Series(False, index=frame.index)
        how = (f"pointdata predict-masks RUN_S {dataset}" if mask == "predicted"
               else f"pointdata masks import {dataset} ... (or mask = \"predicted\")")
        out[~has] = f"no {mask} mask ({how})"
    if use_d:
        has = frame["depth"].notna() if "depth" in frame else pd.Series(False, index=frame.index)
        out[~has] = f"no depth map (pointdata depth {dataset} --provider NAME)"
    check_sizes(frame[out.isna()], dataset, ["depth"] * use_d + [col] * use_b)
    return out


def check_sizes(frame: pd.DataFrame, dataset: str | Path, columns: list[str]) -> None:
    """A stored depth map or mask whose size is not its image's is an error naming the file (PNG headers only)."""
    from ..imageinfo import image_size

    root = Path(dataset)
    for c in columns:
        for rel, w, h, sid in zip(frame[c], frame["width"], frame["height"], frame["sample_id"]):
            if not isinstance(rel, str):
                continue
            path = root / rel
            try:
                size = image_size(path)
            except OSError as err:
                raise ChannelError(f"missing or unreadable ({err.strerror})", path=path, item=str(sid)) from err
            if size is None:
                raise ChannelError("not a PNG file, or its header is damaged", path=path, item=str(sid))
            if tuple(size) != (int(w), int(h)):
                err_t = DepthError if c == "depth" else ChannelError
                raise err_t(f"{'depth map' if c == 'depth' else 'mask'} is {size[0]}x{size[1]}, its image is "
                            f"{int(w)}x{int(h)} (width x height)", path=path, item=str(sid))


INFERNO_NORM = ((INFERNO_RGB.astype(np.float32) / 255.0 - MEAN) / STD).astype(np.float32)  # (256, 3), normalised


def depth_levels(depth: Any, encodings: list[str]) -> Any:
    """:func:`pointdata.depth.depth_to_u8` on a batch, on its device: (B, H, W) stored depth (torch) -> (B, H, W)
    int64 levels 0..255 (inverse depth min-max per image over valid pixels onto 1..255, 0 = no depth), float64
    as the lookup table is built, so the levels are the same as the CPU function's."""
    import torch

    d = depth.to(torch.float64)
    valid = d > 0
    metric = torch.tensor([e == "metric_mm" for e in encodings], device=d.device).view(-1, 1, 1)
    v = torch.where(metric & valid, 1.0 / d.clamp(min=1.0), d)  # relative encodings are inverse depth already
    inf = torch.tensor(float("inf"), dtype=d.dtype, device=d.device)
    lo = torch.where(valid, v, inf).amin((1, 2), keepdim=True)
    hi = torch.where(valid, v, -inf).amax((1, 2), keepdim=True)
    span = hi - lo
    u = torch.where(span > 0, 1 + 254 * (v - lo) / torch.where(span > 0, span, 1.0), torch.full_like(v, 255.0))
    return torch.where(valid, u.round().clamp(1, 255), 0).long()


def input_channels(planes: dict[str, Any], info: dict[str, list], inputs: str) -> Any:
    """D (3, the normalised colour map of :func:`depth_levels`) then B (1, mask / 255) of a batch, on the
    planes' device: float (B, k, H, W). ``planes`` from :func:`load_arrays` (``depth`` raw 16-bit, ``b`` the
    stored 0 / 255 mask), resized and flipped with the image by the loader."""
    import torch

    use_d, use_b = parse_inputs(inputs)
    parts = []
    if use_d:
        dep = planes["depth"]
        lut = torch.from_numpy(INFERNO_NORM).to(dep.device)
        parts.append(lut[depth_levels(dep, list(info["depth_encoding"]))].permute(0, 3, 1, 2))
    if use_b:
        parts.append(planes["b"].to(torch.float32).div(255.0).unsqueeze(1))
    return torch.cat(parts, 1)


def render_d(depth_u16: np.ndarray, encoding: str) -> np.ndarray:
    """The paper's D as uint8 RGB (H, W, 3)."""
    return INFERNO_RGB[depth_to_u8(depth_u16, encoding)]


def _read(root: Path, rel: Any, flags: int, what: str, sid: str, shape: tuple[int, int] | None) -> np.ndarray:
    if not isinstance(rel, str):
        raise ChannelError(f"no {what} for this sample", item=sid)
    path = root / rel
    a = cv2.imread(str(path), flags)
    if a is None:
        raise ChannelError(f"{what} missing or unreadable", path=path, item=sid)
    if shape is not None and a.shape[:2] != tuple(shape):
        err = DepthError if what == "depth map" else ChannelError
        raise err(f"{what} is {a.shape[1]}x{a.shape[0]}, its image is {shape[1]}x{shape[0]} (width x height)",
                  path=path, item=sid)
    return a


def build_arrays(bgr: np.ndarray, depth_u16: np.ndarray | None, mask: np.ndarray | None, inputs: str,
                 depth_encoding: str = "relative_inverse") -> dict[str, Any]:
    """The task's arrays from in-memory images, as stored (no per-pixel work: that is :func:`input_channels`,
    on the device): ``image`` (H, W, 3) uint8 BGR as OpenCV decodes it and, unless ``inputs == "I"``,
    ``planes`` ``{"depth": (H, W) uint16, "b": (H, W) uint8 0 / 255}`` (those ``inputs`` uses) and ``info``
    ``{"depth_encoding": ...}``."""
    use_d, use_b = parse_inputs(inputs)
    out: dict[str, Any] = {"image": bgr}
    if not (use_d or use_b):
        return out
    planes = {}
    if use_d:
        planes["depth"] = depth_u16
    if use_b:
        planes["b"] = mask
    out["planes"] = planes
    out["info"] = {"depth_encoding": depth_encoding}
    return out


def load_arrays(root: str | Path, row: pd.Series | dict, inputs: str, mask: str,
                depth_encoding: str = "relative_inverse") -> dict[str, np.ndarray]:
    """:func:`build_arrays` from the stored files of a sample (sizes checked against the image)."""
    root = Path(root)
    use_d, use_b = parse_inputs(inputs)
    sid = str(row["sample_id"])
    bgr = _read(root, row["image"], cv2.IMREAD_COLOR, "image", sid, None)
    h, w = bgr.shape[:2]
    d16 = m = None
    if use_d:
        d16 = _read(root, row.get("depth"), cv2.IMREAD_UNCHANGED, "depth map", sid, (h, w))
        if d16.dtype != np.uint16 or d16.ndim != 2:
            raise DepthError(f"depth map must be single-channel uint16, got {d16.dtype} {d16.shape}",
                             path=root / str(row["depth"]), item=sid)
    if use_b:
        m = _read(root, row.get(mask_column(mask)), cv2.IMREAD_GRAYSCALE, f"{mask} mask", sid, (h, w))
    return build_arrays(bgr, d16, m, inputs, depth_encoding)


def stored_arrays(root: str | Path, row: pd.Series | dict, inputs: str, mask: str,
                  depth_encoding: str = "relative_inverse") -> dict[str, Any]:
    """:func:`load_arrays` as :class:`pointdata.tasks.Stored` files, decoded by the engine's loader (straight into
    the batch when they have the recipe's size; the loader checks each plane's size against the image's)."""
    from ..tasks import Stored, stored_image

    use_d, use_b = parse_inputs(inputs)
    sid = str(row["sample_id"])
    img = stored_image(root, row)
    out: dict[str, Any] = {"image": img}
    if not (use_d or use_b):
        return out
    planes = {}
    if use_d:
        rel = row.get("depth")
        if not isinstance(rel, str):
            raise ChannelError("no depth map for this sample", item=sid)
        planes["depth"] = Stored(f"{root}/{rel}", cv2.IMREAD_UNCHANGED, "depth map", sid, size=img.size, ndim=2,
                                 dtype="uint16", error=DepthError)
    if use_b:
        rel = row.get(mask_column(mask))
        if not isinstance(rel, str):
            raise ChannelError(f"no {mask} mask for this sample", item=sid)
        planes["b"] = Stored(f"{root}/{rel}", cv2.IMREAD_GRAYSCALE, f"{mask} mask", sid, size=img.size, ndim=2,
                             error=ChannelError)
    out["planes"] = planes
    out["info"] = {"depth_encoding": depth_encoding}
    return out

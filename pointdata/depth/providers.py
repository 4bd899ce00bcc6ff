"""Depth providers: plugins that turn a stored sample into a depth map.

A provider is a class with a ``name``, a ``kind`` (``"metric"``: millimetres, or ``"relative"``:
relative inverse depth, larger = nearer, as MiDaS and Depth Anything give), ``settings()``
(what is recorded in pointdata.json) and ``predict(images, rows) -> list of float32 (H, W)``.
``images`` are the stored BGR uint8 frames; ``rows`` their samples.parquet rows (for the truth
provider, which reads files instead of looking at pixels).

Built in: ``truth`` (synthetic sessions' rendered depth), ``midas`` (``torch.hub.load`` on a
local MiDaS repository + a local weights file), ``depth-anything`` (transformers, a local model
folder). Others register with :func:`register_provider` or through the entry-point group
``pointdata.depth_providers`` (``name = "package.module:ProviderClass"``).
Nothing is downloaded: a provider whose files are absent is a :class:`DepthError` naming them.
"""

from __future__ import annotations

from importlib import metadata
from pathlib import Path
from typing import Any, Callable

import cv2
import numpy as np
import pandas as pd

from ..errors import PointdataError
from ..dataset.schema import SessionRecord


class DepthError(PointdataError):
    """Depth cannot be computed or read as asked."""


TRUTH_DEPTH_DIR = Path("truth") / "depth"  # SESSION/truth/depth/{frame_index:06d}.png, uint16 mm, 0 = none


class DepthProvider:
    """Base class. Subclasses set ``name`` and ``kind`` and implement :meth:`predict`."""

    name: str = ""
    kind: str = "relative"  # "metric" (mm) or "relative" (relative inverse depth)
    batch_size: int = 8

    def settings(self) -> dict[str, Any]:
        return {}

    def predict(self, images: list[np.ndarray], rows: list[pd.Series]) -> list[np.ndarray]:
        raise NotImplementedError


def _need(path: Path, what: str, flag: str) -> Path:
    if not path.exists():
        raise DepthError(f"{what} not found (give it with {flag}; nothing is downloaded)", path=path)
    return path


class TruthProvider(DepthProvider):
    """The synthetic renderer's depth: ``SESSION/truth/depth/{frame_index:06d}.png`` (uint16 mm, 0 = none)
    at the recording's image size, resized to the stored size (nearest by pixel centre: no blending with 0)."""

    name = "truth"
    kind = "metric"
    batch_size = 32

    def __init__(self, sessions: dict[str, SessionRecord]):
        self.sessions = sessions

    def settings(self) -> dict[str, Any]:
        return {"source": str(TRUTH_DEPTH_DIR / "{frame_index:06d}.png"), "unit": "mm"}

    def path(self, row: pd.Series) -> Path:
        rec = self.sessions.get(str(row["session"]))
        directory = rec.directory if rec is not None else None
        if not directory:
            raise DepthError("the truth provider needs the sample's session folder; this sample has none "
                             "(still images from add-images have no rendered depth)", item=str(row["sample_id"]))
        return Path(directory) / TRUTH_DEPTH_DIR / f"{int(row['frame_index']):06d}.png"

    def missing(self, rows: pd.DataFrame) -> list[Path]:
        return [p for p in (self.path(r) for _, r in rows.iterrows()) if not p.is_file()]

    def predict(self, images, rows):
        out = []
        for img, row in zip(images, rows):
            path = self.path(row)
            d = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
            if d is None:
                raise DepthError("truth depth missing or unreadable", path=path, item=str(row["sample_id"]))
            if d.dtype != np.uint16 or d.ndim != 2:
                raise DepthError(f"truth depth must be single-channel uint16 millimetres, got {d.dtype} with shape "
                                 f"{d.shape}", path=path)
            sw, sh = row.get("source_width"), row.get("source_height")
            if pd.notna(sw) and pd.notna(sh) and (d.shape[1], d.shape[0]) != (int(sw), int(sh)):
                raise DepthError(f"depth map is {d.shape[1]}x{d.shape[0]}, the recording's images are "
                                 f"{int(sw)}x{int(sh)} (width x height)", path=path, item=str(row["sample_id"]))
            h, w = img.shape[:2]
            if d.shape != (h, w):
                d = cv2.resize(d, (w, h), interpolation=cv2.INTER_NEAREST_EXACT)  # by pixel centre, as masks
            out.append(d.astype(np.float32))
        return out


def _torch_device(device: str | None):
    import torch

    if device:
        return torch.device(device)
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


class MidasProvider(DepthProvider):
    """MiDaS through ``torch.hub.load(repo, model, source="local", pretrained=False)`` and a local state dict.

    Preprocessing as MiDaS's own transforms: RGB in [0, 1], the shorter side resized to ``input_size``
    (default 256 for ``MiDaS_small``, else 384) rounded to a multiple of 32, normalised with ImageNet
    mean/std (``MiDaS_small``, ``MiDaS``) or 0.5/0.5 (``DPT_*``); the output (relative inverse
    depth) resized back bicubically, as MiDaS's run.py does.
    """

    name = "midas"
    kind = "relative"

    def __init__(self, repo: str | Path | None = None, model: str = "MiDaS_small", weights: str | Path | None = None,
                 input_size: int | None = None, device: str | None = None, batch_size: int = 8, **_: Any):
        if repo is None or weights is None:
            raise DepthError("the midas provider needs --repo (a local MiDaS repository with hubconf.py) and "
                             "--weights (its .pt state dict); nothing is downloaded")
        self.repo = _need(Path(repo), "MiDaS repository", "--repo")
        _need(self.repo / "hubconf.py", "hubconf.py of the MiDaS repository", "--repo")
        self.weights = _need(Path(weights), "MiDaS weights file", "--weights")
        self.model_name = model
        self.input_size = int(input_size or (256 if model == "MiDaS_small" else 384))
        dpt = model.startswith("DPT")
        self.mean = np.array([0.5, 0.5, 0.5] if dpt else [0.485, 0.456, 0.406], np.float32)
        self.std = np.array([0.5, 0.5, 0.5] if dpt else [0.229, 0.224, 0.225], np.float32)
        self.batch_size = batch_size
        self.device_name = device
        self._model = None

    def settings(self):
        return {"repo": str(self.repo.resolve()), "model": self.model_name, "weights": str(self.weights.resolve()),
                "input_size": self.input_size, "mean": self.mean.tolist(), "std": self.std.tolist()}

    def load(self):
        if self._model is None:
            import torch

            try:
                model = torch.hub.load(str(self.repo), self.model_name, source="local", pretrained=False, trust_repo=True)
            except Exception as err:  # hubconf errors are the repository's: say where
                raise DepthError(f"torch.hub.load({self.model_name!r}, source='local') failed: {type(err).__name__}: "
                                 f"{err}", path=self.repo) from err
            try:
                state = torch.load(self.weights, map_location="cpu", weights_only=True)
                if isinstance(state, dict) and "model" in state and isinstance(state["model"], dict):
                    state = state["model"]
                model.load_state_dict(state)
            except Exception as err:
                raise DepthError(f"cannot load the weights into {self.model_name}: {type(err).__name__}: {err}",
                                 path=self.weights) from err
            self.device = _torch_device(self.device_name)
            self._model = model.to(self.device).eval()
        return self._model

    def _size(self, h: int, w: int) -> tuple[int, int]:
        s = self.input_size / min(h, w)
        return max(32, int(round(h * s / 32)) * 32), max(32, int(round(w * s / 32)) * 32)

    def predict(self, images, rows):
        import torch

        model = self.load()
        h, w = images[0].shape[:2]
        nh, nw = self._size(h, w)
        batch = []
        for img in images:
            rgb = cv2.cvtColor(img, cv2.COLOR_BGR2RGB).astype(np.float32) / 255.0
            rgb = cv2.resize(rgb, (nw, nh), interpolation=cv2.INTER_CUBIC)
            batch.append(((rgb - self.mean) / self.std).transpose(2, 0, 1))
        x = torch.from_numpy(np.stack(batch)).to(self.device)
        with torch.inference_mode():
            y = model(x)
            if y.ndim == 3:
                y = y[:, None]
            y = torch.nn.functional.interpolate(y.float(), size=(h, w), mode="bicubic", align_corners=False)[:, 0]
        return [a for a in y.cpu().numpy().astype(np.float32)]


class DepthAnythingProvider(DepthProvider):
    """Depth Anything (or any transformers depth-estimation model) from a local folder:
    ``AutoImageProcessor`` + ``AutoModelForDepthEstimation.from_pretrained(folder, local_files_only=True)``;
    ``predicted_depth`` (relative inverse depth) resized back bicubically."""

    name = "depth-anything"
    kind = "relative"

    def __init__(self, model_dir: str | Path | None = None, device: str | None = None, batch_size: int = 8, **_: Any):
        if model_dir is None:
            raise DepthError("the depth-anything provider needs --model-dir (a local transformers model folder with "
                             "config.json, the weights and preprocessor_config.json); nothing is downloaded")
        self.model_dir = _need(Path(model_dir), "Depth Anything model folder", "--model-dir")
        for f in ("config.json", "preprocessor_config.json"):
            _need(self.model_dir / f, f"{f} of the model folder", "--model-dir")
        self.batch_size = batch_size
        self.device_name = device
        self._model = None

    def settings(self):
        return {"model_dir": str(self.model_dir.resolve())}

    def load(self):
        if self._model is None:
            try:
                from transformers import AutoImageProcessor, AutoModelForDepthEstimation
            except ImportError as err:
                raise DepthError("the depth-anything provider needs transformers: `pip install transformers` "
                                 "(or `pip install pointdata[depth]`)") from err
            try:
                self.processor = AutoImageProcessor.from_pretrained(str(self.model_dir), local_files_only=True)
                model = AutoModelForDepthEstimation.from_pretrained(str(self.model_dir), local_files_only=True)
            except Exception as err:
                raise DepthError(f"cannot load the model: {type(err).__name__}: {err}", path=self.model_dir) from err
            self.device = _torch_device(self.device_name)
            self._model = model.to(self.device).eval()
        return self._model

    def predict(self, images, rows):
        import torch

        model = self.load()
        h, w = images[0].shape[:2]
        inputs = self.processor(images=[cv2.cvtColor(i, cv2.COLOR_BGR2RGB) for i in images], return_tensors="pt")
        with torch.inference_mode():
            y = model(pixel_values=inputs["pixel_values"].to(self.device)).predicted_depth
            y = torch.nn.functional.interpolate(y[:, None].float(), size=(h, w), mode="bicubic", align_corners=False)[:, 0]
        return [a for a in y.cpu().numpy().astype(np.float32)]


_REGISTRY: dict[str, Callable[..., DepthProvider]] = {
    "truth": TruthProvider,
    "midas": MidasProvider,
    "depth-anything": DepthAnythingProvider,
}


def register_provider(name: str, factory: Callable[..., DepthProvider]) -> None:
    """Add a provider (a class or factory taking the options as keyword arguments)."""
    _REGISTRY[name] = factory


def provider_names() -> list[str]:
    _load_entry_points()
    return sorted(_REGISTRY)


def _load_entry_points() -> None:
    for ep in metadata.entry_points(group="pointdata.depth_providers"):
        if ep.name not in _REGISTRY:
            _REGISTRY[ep.name] = ep.load()


def make_provider(name: str, *, sessions: dict[str, SessionRecord] | None = None, **options: Any) -> DepthProvider:
    """The provider ``name`` built with ``options`` (None values dropped)."""
    _load_entry_points()
    if name not in _REGISTRY:
        raise DepthError(f"unknown depth provider {name!r}; known: {', '.join(sorted(_REGISTRY))}", item="--provider")
    opts = {k: v for k, v in options.items() if v is not None}
    if name == "truth":
        return TruthProvider(sessions or {})
    return _REGISTRY[name](**opts)

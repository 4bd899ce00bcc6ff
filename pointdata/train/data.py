"""From samples to batches: decode, crop, resize, augment, normalise (imports torch).

:class:`TaskDataset` is a map-style torch Dataset over the rows of one split side. Per item it asks
the task for the arrays of the sample (:meth:`pointdata.tasks.Task.load`), crops them to ``box`` when
the task gives one, resizes to the recipe's ``[input]`` size (image and planes: area / linear; masks
and the task's :attr:`~pointdata.tasks.Task.nearest_planes`: nearest), applies the geometric
augmentation (``hflip``: image, planes and mask together, ``cv2.flip``), draws the photometric one,
and asks the task for the targets. :meth:`TaskDataset.batch` builds a whole batch in place (what the
engine's loader uses: each pixel is copied once, into the batch). Augmentation randomness is row
``index`` of ``numpy.random.default_rng([seed, epoch, 11]).random((n, 9))`` (and 2 more from ``[seed, epoch,
12]``: :func:`draws`), so an
item is the same whatever the worker, the process (DDP), the batch or a resume.

Item (everything a worker hands over is stored pixels plus a few numbers; no per-pixel float work in
workers): ``image`` uint8 (H, W, 3) BGR as decoded, optional ``planes`` ``{name: (H, W) tensor}`` as the task
stored them (PointingNet-E's 16-bit depth map and mask) and ``info`` (their per-sample notes), optional
``photo`` float32 (9,) (the item's photometric augmentation parameters, training only, see
:func:`photometric`), ``index`` int64 (row of the side's frame), and the task's targets.

:func:`model_input` turns a batch into the model's input on its device: RGB in [0, 1], the photometric
augmentation on the batch (colour jitter, blur, cutout: on I only), ImageNet mean/std when ``[input]
normalize``, then the task's extra channels from the planes (:meth:`~pointdata.tasks.Task.input_channels`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pandas as pd
import torch
from torch.utils.data import Dataset

from ..tasks import Stored, Task, TaskError, get_task, read_stored
from .recipe import AugmentConfig, Recipe

MEAN = np.array([0.485, 0.456, 0.406], np.float32)
STD = np.array([0.229, 0.224, 0.225], np.float32)
GREY_RGB = (0.299, 0.587, 0.114)  # luma weights (as cv2's BGR2GRAY) for the saturation jitter
BLUR_RADIUS = 5  # taps each side of the Gaussian blur kernel (cv2 takes 11 taps for its largest sigma, 1.5)
PHOTO_LEN = 9  # alpha, beta, saturation, sigma, cutout y, x, h, w, RGB permutation


def _interpolation(a: np.ndarray, w: int, h: int, nearest: bool) -> int:
    """nearest for masks and the task's nearest planes, else area when shrinking both sides, else linear."""
    if nearest:
        return cv2.INTER_NEAREST
    return cv2.INTER_AREA if a.shape[1] > w and a.shape[0] > h else cv2.INTER_LINEAR


def _resize(a: np.ndarray, w: int, h: int, nearest: bool) -> np.ndarray:
    if a.shape[1] == w and a.shape[0] == h:
        return a
    a = np.ascontiguousarray(a)
    out = cv2.resize(a, (w, h), interpolation=_interpolation(a, w, h, nearest))
    return out if out.ndim == a.ndim else out[..., None]


def _resize_into(a: np.ndarray, dst: np.ndarray, nearest: bool) -> None:
    """:func:`_resize` of ``a`` to ``dst``'s size, written into ``dst`` (the same pixels: one pass, no new array)."""
    h, w = dst.shape[:2]
    a = np.ascontiguousarray(a)
    out = cv2.resize(a, (w, h), dst=dst, interpolation=_interpolation(a, w, h, nearest))
    if out.ctypes.data != dst.ctypes.data:  # pragma: no cover - cv2 allocated (a shape it would not write into dst)
        np.copyto(dst, out.reshape(dst.shape))


def _flip(a: np.ndarray) -> np.ndarray:
    """Mirror left-right (cv2.flip: ~10x faster than a contiguous copy of ``a[:, ::-1]``)."""
    out = cv2.flip(np.ascontiguousarray(a), 1)
    return out if out.ndim == a.ndim else out[..., None]


N_DRAWS = 11  # uniforms per item and epoch: flip, brightness, contrast, saturation, blur?, sigma, cutout?, y, x,
# channel shuffle?, which permutation (the last two from their own generator: the first 9 are as before they came)
CHANNEL_PERMS = ((0, 1, 2), (0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1), (2, 1, 0))


def draws(seed: int, epoch: int, n: int) -> np.ndarray:
    """(n, N_DRAWS) uniforms in [0, 1): row i drives item i's augmentation in this epoch. One generator per
    (seed, epoch), so an item's augmentation depends on (seed, epoch, index) only: not on the worker, the
    process (DDP), the batch or a resume."""
    return np.hstack([np.random.default_rng([seed, epoch, 11]).random((n, 9)),
                      np.random.default_rng([seed, epoch, 12]).random((n, N_DRAWS - 9))])


def photo_params(aug: AugmentConfig, u: np.ndarray, h: int, w: int) -> np.ndarray | None:
    """The photometric augmentation of one item as numbers (None when the recipe has none), from its uniforms ``u``.

    ``[alpha, beta, s, sigma, y, x, ch, cw, perm]``: brightness b and contrast c as ``x' = alpha x + beta mean(x)``
    (alpha = b c, beta = b (1 - c)), saturation s, blur sigma (px, 0 = none), cutout rectangle (ch = 0: none),
    the RGB permutation (index into ``CHANNEL_PERMS``, 0 = none).
    """
    if not (aug.color_jitter or aug.blur or aug.cutout or aug.channel_shuffle):
        return None
    u = u.tolist()
    p = [1.0, 0.0, 1.0, 0.0, 0, 0, 0, 0, 0]  # PHOTO_LEN numbers: no change
    if aug.color_jitter:
        j = aug.color_jitter
        b, c, s = ((1 - j) + 2 * j * v for v in u[1:4])
        p[0], p[1], p[2] = b * c, b * (1 - c), s
    if aug.blur and u[4] < aug.blur:
        p[3] = 0.5 + u[5]
    if aug.cutout and u[6] < aug.cutout:
        ch, cw = max(1, int(h * aug.cutout_size)), max(1, int(w * aug.cutout_size))
        p[4:8] = min(int(u[7] * (h - ch + 1)), h - ch), min(int(u[8] * (w - cw + 1)), w - cw), ch, cw
    if aug.channel_shuffle and u[9] < aug.channel_shuffle:
        p[8] = 1 + min(int(u[10] * 5), 4)  # one of the 5 permutations other than the identity
    return np.array(p, np.float32)


def augment(arrays: dict[str, Any], aug: AugmentConfig, u: np.ndarray) -> tuple[bool, np.ndarray | None]:
    """In place: the geometric augmentation on every spatial array (image, planes, mask together), from the
    item's uniforms ``u`` (:func:`draws`); returns (flipped, the photometric parameters for :func:`photometric`,
    None when there are none). (:meth:`TaskDataset.batch` flips into the batch instead, with the same draws.)"""
    flipped = bool(aug.hflip and u[0] < aug.hflip)
    if flipped:
        for k in ("image", "mask"):
            if k in arrays:
                arrays[k] = _flip(arrays[k])
        if "planes" in arrays:
            arrays["planes"] = {k: _flip(v) for k, v in arrays["planes"].items()}
    h, w = arrays["image"].shape[:2]
    return flipped, photo_params(aug, u, h, w)


def photometric(x: torch.Tensor, photo: torch.Tensor) -> torch.Tensor:
    """The photometric augmentation of a batch ``x`` (B, 3, H, W) RGB in [0, 1] (the image only, never the
    extra channels), with per-item parameters ``photo`` (B, 9) from :func:`photo_params`: brightness and
    contrast about the image's mean, saturation towards its luma (each clamped to [0, 1]), Gaussian blur
    (separable, reflected border), cutout to black, a permutation of R, G, B. Deterministic (elementwise ops and convolutions)."""
    import torch.nn.functional as F

    p = photo.detach().to("cpu", torch.float32)  # decisions and rectangles on the host; values on the device
    pd_ = photo.to(x.device, torch.float32)
    n = x.shape[0]
    if bool(((p[:, 0] != 1) | (p[:, 1] != 0)).any()):
        mean = x.mean((1, 2, 3))
        x = (x * pd_[:, 0].view(n, 1, 1, 1) + (pd_[:, 1] * mean).view(n, 1, 1, 1)).clamp_(0, 1)
    if bool((p[:, 2] != 1).any()):
        grey = (x * torch.tensor(GREY_RGB, device=x.device, dtype=x.dtype).view(1, 3, 1, 1)).sum(1, keepdim=True)
        x = torch.lerp(grey.expand_as(x), x, pd_[:, 2].view(n, 1, 1, 1)).clamp_(0, 1)
    sel = torch.nonzero(p[:, 3] > 0).flatten()
    if len(sel):
        r = BLUR_RADIUS
        s = pd_[sel.to(x.device), 3].view(-1, 1)
        t = torch.arange(-r, r + 1, device=x.device, dtype=x.dtype).view(1, -1)
        k = torch.exp(-0.5 * (t / s) ** 2)
        k = (k / k.sum(1, keepdim=True)).repeat_interleave(3, 0)  # (m * 3, 2r + 1)
        m, _, hh, ww = len(sel), *x.shape[1:]
        mode = "reflect" if min(hh, ww) > r else "replicate"
        y = x[sel.to(x.device)].reshape(1, m * 3, hh, ww)
        y = F.conv2d(F.pad(y, (r, r, 0, 0), mode=mode), k.view(m * 3, 1, 1, -1), groups=m * 3)
        y = F.conv2d(F.pad(y, (0, 0, r, r), mode=mode), k.view(m * 3, 1, -1, 1), groups=m * 3)
        x[sel.to(x.device)] = y.view(m, 3, hh, ww)
    for i in torch.nonzero(p[:, 6] > 0).flatten().tolist():
        y0, x0, ch, cw = (int(v) for v in p[i, 4:8])
        x[i, :, y0:y0 + ch, x0:x0 + cw] = 0
    if bool((p[:, 8] > 0).any()):  # RGB permutation per item (a gather: deterministic)
        idx = torch.tensor(CHANNEL_PERMS, device=x.device)[p[:, 8].long().to(x.device)]
        x = torch.gather(x, 1, idx.view(n, 3, 1, 1).expand_as(x))
    return x


class TaskDataset(Dataset):
    def __init__(self, root: str | Path, frame: pd.DataFrame, recipe: Recipe, task: Task, *, train: bool):
        self.root = Path(root)
        self.frame = frame.reset_index(drop=True)
        self.rows = self.frame.to_dict("records")  # plain dicts: pandas row access costs ~1 ms an item
        self.recipe = recipe
        self.task = task
        self.options = task.parse_options(recipe.task)
        self.train = train
        self.epoch = 0
        n = 3 + task.extra_channels(self.options)
        if n != recipe.input.channels:
            raise TaskError(f"task {task.name!r} builds {n} input channels but [input] channels = {recipe.input.channels}",
                            item="input.channels")

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)
        self._draws = None

    def uniforms(self, i: int) -> np.ndarray:
        """Item i's augmentation uniforms in this epoch (:func:`draws`)."""
        if getattr(self, "_draws", None) is None:
            self._draws = draws(self.recipe.seed, self.epoch, len(self))
        return self._draws[i]

    def __len__(self) -> int:
        return len(self.frame)

    def arrays(self, i: int) -> dict[str, Any]:
        """Decoded, cropped and resized arrays of item i (before augmentation)."""
        a = self._decode(self.task.load(self.root, self.rows[i], self.recipe, self.options), {})
        return resize_arrays(a, self.recipe, self.task.nearest_planes)

    def _decode(self, a: dict[str, Any], done: dict[str, np.ndarray]) -> dict[str, Any]:
        """Decode what the task left as :class:`~pointdata.tasks.Stored` files (the keys in ``done`` were decoded
        into the batch already: those arrays), check the planes' sizes against the image's and crop to ``box``
        (not resized)."""
        a["image"] = img = done["image"] if "image" in done else read_stored(a["image"])
        if "planes" in a:
            planes = {}
            for k, v in a["planes"].items():
                p = done[f"planes.{k}"] if f"planes.{k}" in done else read_stored(v)
                if p.shape[:2] != img.shape[:2]:
                    src = v if isinstance(v, Stored) else None
                    raise ((src.error or TaskError) if src else TaskError)(
                        f"{src.what if src else k} is {p.shape[1]}x{p.shape[0]}, its image is {img.shape[1]}x{img.shape[0]} "
                        "(width x height)", path=src.path if src else None, item=src.item if src else None)
                planes[k] = p
            a["planes"] = planes
        if "mask" in a:
            a["mask"] = done["mask"] if "mask" in done else read_stored(a["mask"])
        box = a.pop("box", None)
        if box is not None:
            x0, y0, x1, y1 = box
            for k in ("image", "mask"):
                if k in a:
                    a[k] = a[k][y0:y1, x0:x1]
            if "planes" in a:
                a["planes"] = {k: v[y0:y1, x0:x1] for k, v in a["planes"].items()}
        return a

    def __getitem__(self, i: int) -> dict[str, Any]:
        """One item (what :meth:`batch` gives for a batch of one, unbatched)."""
        a = self.arrays(i)
        flipped, photo = False, None
        if self.train:
            flipped, photo = augment(a, self.recipe.augment, self.uniforms(i))
        item = {"image": torch.from_numpy(a["image"]),  # (H, W, 3) BGR uint8: made RGB CHW float on the device
                "index": i}
        if "planes" in a:
            item["planes"] = {k: torch.from_numpy(v) for k, v in a["planes"].items()}
            item["info"] = a.get("info", {})
        if photo is not None:
            item["photo"] = torch.from_numpy(photo)
        item.update(self.task.targets(self.rows[i], a, flipped=flipped, options=self.options))
        return item

    def batch(self, indices: list[int]) -> dict[str, Any]:
        """The batch of ``indices``, as ``default_collate([self[i] for i in indices])`` gives it, built in place.

        Every spatial array (image, planes, mask) goes into a batch array once: a stored file of the recipe's
        size is decoded straight into it (``cv2.imread`` into the batch row; flipped there in place when its item
        is), any other is resized into its row (``cv2.resize`` into it) or copied there (flipped on the way). The
        targets see those rows; a target tensor that *is* its item's mask row (the S task thresholds the mask in
        place) becomes the batch's target without a copy. In shared memory inside a DataLoader worker, as
        torch's collate does; in this process, arrays recycled from a pool. So a pixel is written at most once
        after decoding, resizing included."""
        from torch.utils.data import default_collate

        n = len(indices)
        w, h = self.recipe.input.width, self.recipe.input.height
        aug = self.recipe.augment
        nearest = set(self.task.nearest_planes)
        bufs: dict[str, np.ndarray] = {}
        rest, photos, info = [], [], []
        for j, i in enumerate(indices):
            a = self.task.load(self.root, self.rows[i], self.recipe, self.options)
            u = self.uniforms(i) if self.train else None
            flipped = bool(u is not None and aug.hflip and u[0] < aug.hflip)
            done: dict[str, np.ndarray] = {}
            if a.get("box") is None:
                img = a["image"]
                for k, v in _spatial(a).items():
                    if not isinstance(v, Stored):
                        continue
                    size = v.size
                    if size is None and k == "mask" and isinstance(img, Stored):
                        size = img.size  # a mask is stored at its image's size (a file that is not: read_into says no)
                    if size != (w, h):
                        continue
                    if k not in bufs:
                        bufs[k] = _batch_buffer((n, h, w, 3)[:v.ndim + 1], np.dtype(v.dtype))
                    if bufs[k][j].shape == ((h, w, 3)[:v.ndim]) and v.read_into(bufs[k][j]):
                        done[k] = bufs[k][j]
                        if flipped:
                            cv2.flip(done[k], 1, dst=done[k])
            a = self._decode(a, done)
            photo = photo_params(aug, u, h, w) if u is not None else None  # (flipped: above; the flips are below)
            for k, v in _spatial(a).items():
                if k in done:
                    continue
                if k not in bufs:
                    bufs[k] = _batch_buffer((n, h, w, *v.shape[2:]), v.dtype)
                dst = bufs[k][j]
                if dst.shape[2:] != v.shape[2:] or dst.dtype != v.dtype:
                    raise TaskError(f"item {k} is {v.dtype} {v.shape}, the batch's {dst.dtype} {dst.shape}",
                                    item=str(self.rows[i]["sample_id"]))
                if v.shape[:2] != (h, w):
                    _resize_into(v, dst, k == "mask" or (k.startswith("planes.") and k[len("planes."):] in nearest))
                    if flipped:
                        cv2.flip(dst, 1, dst=dst)
                elif flipped:
                    cv2.flip(v, 1, dst=dst)
                else:
                    np.copyto(dst, v)
            a["image"] = bufs["image"][j]  # as the targets see it: final size, flipped
            if "planes" in a:
                a["planes"] = {k: bufs[f"planes.{k}"][j] for k in a["planes"]}
            if "mask" in a:
                a["mask"] = bufs["mask"][j]
            if photo is not None:
                photos.append(photo)
            if "planes" in a:
                info.append(a.get("info", {}))
            rest.append(self.task.targets(self.rows[i], a, flipped=flipped, options=self.options))
        masks = bufs.pop("mask", None)
        out: dict[str, Any] = {"image": torch.from_numpy(bufs.pop("image")), "index": torch.tensor(indices, dtype=torch.int64)}
        if bufs:
            out["planes"] = {k.split(".", 1)[1]: torch.from_numpy(v) for k, v in bufs.items()}
            out["info"] = default_collate(info)
        if photos:
            out["photo"] = torch.from_numpy(np.stack(photos))
        out.update(_collate_targets(rest, masks))
        return out


def _spatial(a: dict[str, Any]) -> dict[str, Any]:
    """An item's spatial arrays (or :class:`~pointdata.tasks.Stored` files) by batch key: ``image``,
    ``planes.<name>``, ``mask``."""
    out = {"image": a["image"], **{f"planes.{k}": v for k, v in a.get("planes", {}).items()}}
    if "mask" in a:
        out["mask"] = a["mask"]
    return out


def _collate_targets(rest: list[dict[str, Any]], rows: np.ndarray | None = None) -> dict[str, Any]:
    """default_collate of the items' targets; tensors of one shape stacked into a batch array (:func:`_batch_buffer`).
    ``rows``: a batch array (the masks); a target whose every item's tensor is that item's row of it, whole, is
    that array (what stacking would copy there)."""
    from torch.utils.data import default_collate

    out = {}
    for k in rest[0]:
        vals = [r[k] for r in rest]
        v0 = vals[0]
        if rows is not None and _is_rows(vals, rows):
            out[k] = torch.from_numpy(rows).view(len(vals), *v0.shape)
            continue
        if isinstance(v0, torch.Tensor) and all(isinstance(v, torch.Tensor) and v.shape == v0.shape and v.dtype == v0.dtype
                                                for v in vals):
            buf = torch.from_numpy(_batch_buffer((len(vals), *v0.shape), torch.empty(0, dtype=v0.dtype).numpy().dtype))
            out[k] = torch.stack(vals, out=buf)
        else:
            out[k] = default_collate(vals)
    return out


def _is_rows(vals: list[Any], rows: np.ndarray) -> bool:
    """Whether tensor ``vals[j]`` is exactly row j of the batch array ``rows`` (same memory, same bytes) for every j."""
    if len(vals) != len(rows):
        return False
    step = rows[0].nbytes
    base = rows.ctypes.data
    dtype = torch.from_numpy(rows[:0]).dtype
    for j, v in enumerate(vals):
        if not (isinstance(v, torch.Tensor) and v.dtype == dtype and v.data_ptr() == base + j * step
                and v.numel() * v.element_size() == step and v.is_contiguous()):
            return False
    return True


_POOL: list[np.ndarray] = []  # batch arrays of the main process, reused once nothing else refers to them
_POOL_LOCK = __import__("threading").Lock()


def _batch_buffer(shape: tuple[int, ...], dtype: np.dtype) -> np.ndarray:
    """An empty array for a batch: in shared memory inside a DataLoader worker (sent to the main process
    without a copy, as torch's default_collate does); in the main process one of the pool's arrays that no
    batch refers to any more (the tensors of a batch hold a reference to their array), else a new one."""
    import sys

    from torch.utils.data import get_worker_info

    if get_worker_info() is not None:
        t = torch.from_numpy(np.empty(0, dtype))
        storage = t._typed_storage()._new_shared(int(np.prod(shape)), device=t.device)
        return t.new(storage).resize_(*shape).numpy()
    with _POOL_LOCK:  # loader threads share the pool; a returned array is referenced by its caller, so never re-issued
        for a in _POOL:
            if a.shape == shape and a.dtype == dtype and sys.getrefcount(a) == 3:  # the pool, ``a``, getrefcount's argument
                return a
        a = np.empty(shape, dtype)
        _POOL.append(a)
        del _POOL[:-32]
        return a


class BatchedView(Dataset):
    """``ds`` for a DataLoader with ``batch_size``: its fetcher calls ``__getitems__`` (= ``ds.batch``) once per batch
    and the collate function passes the built batch through (:func:`pass_batch`)."""

    def __init__(self, ds: TaskDataset):
        self.ds = ds

    def __len__(self) -> int:
        return len(self.ds)

    def __getitem__(self, i: int) -> dict[str, Any]:
        return self.ds[i]

    def __getitems__(self, indices: list[int]) -> dict[str, Any]:
        return self.ds.batch(list(indices))


def pass_batch(batch: dict[str, Any]) -> dict[str, Any]:
    return batch


class ThreadedBatches:
    """The batches of ``order`` (``batch`` items each, the last one shorter), built by :meth:`TaskDataset.batch` in
    ``threads`` threads of this process and yielded in order (``2 * threads`` batches ahead). Decoding
    (cv2.imread) releases the GIL, so threads decode in parallel; a batch never crosses a process boundary
    (no shared-memory copy, no pickling): what the engine uses for ``workers > 0``."""

    def __init__(self, ds: TaskDataset, order: list[int], batch: int, threads: int):
        self.ds, self.threads = ds, max(1, int(threads))
        self.batches = [order[k:k + batch] for k in range(0, len(order), batch)]

    def __len__(self) -> int:
        return len(self.batches)

    def __iter__(self):
        from collections import deque
        from concurrent.futures import ThreadPoolExecutor

        ex = ThreadPoolExecutor(self.threads, thread_name_prefix="pointdata-loader")
        try:
            todo, ahead = iter(self.batches), deque()
            for b in todo:
                ahead.append(ex.submit(self.ds.batch, b))
                if len(ahead) >= 2 * self.threads:
                    break
            while ahead:
                out = ahead.popleft().result()
                nxt = next(todo, None)
                if nxt is not None:
                    ahead.append(ex.submit(self.ds.batch, nxt))
                yield out
        finally:
            ex.shutdown(wait=True, cancel_futures=True)


def resize_arrays(a: dict[str, Any], recipe: Recipe, nearest_planes: tuple[str, ...] = ()) -> dict[str, Any]:
    """``image`` and ``planes`` (area / linear; nearest for ``nearest_planes``) and ``mask`` (nearest) resized to
    the recipe's input size."""
    w, h = recipe.input.width, recipe.input.height
    a["image"] = np.ascontiguousarray(_resize(a["image"], w, h, False))
    if "mask" in a:
        a["mask"] = _resize(a["mask"], w, h, True)
    if "planes" in a:
        a["planes"] = {k: np.ascontiguousarray(_resize(v, w, h, k in nearest_planes)) for k, v in a["planes"].items()}
    return a


def net_item(arrays: dict[str, Any], recipe: Recipe) -> dict[str, Any]:
    """One inference item as :class:`TaskDataset` builds it (no augmentation), from a task's arrays (``image``,
    optional ``planes`` / ``info``); batch items with :func:`collate` and pass the batch to :func:`model_input`."""
    task = get_task(recipe.data.task)
    a = resize_arrays({k: v for k, v in arrays.items() if k in ("image", "planes")}, recipe, task.nearest_planes)
    item = {"image": torch.from_numpy(a["image"])}
    if "planes" in a:
        item["planes"] = {k: torch.from_numpy(v) for k, v in a["planes"].items()}
        item["info"] = dict(arrays.get("info", {}))
    return item


def collate(items: list[dict[str, Any]]) -> dict[str, Any]:
    """Items -> a batch, as the DataLoader does it (torch's default_collate)."""
    from torch.utils.data import default_collate

    return default_collate(items)


def model_input(batch: dict[str, Any], recipe: Recipe, device: Any) -> torch.Tensor:
    """The model's input for a batch, on ``device``: RGB in [0, 1], the photometric augmentation when the batch
    has ``photo``, ImageNet-normalised (``[input] normalize``), then the task's channels from ``planes``."""
    x = batch["image"].to(device, non_blocking=True).permute(0, 3, 1, 2)[:, [2, 1, 0]].float().div_(255.0)
    if "photo" in batch:
        x = photometric(x, batch["photo"])
    if recipe.input.normalize:
        mean = torch.tensor(MEAN, device=device).view(1, 3, 1, 1)
        std = torch.tensor(STD, device=device).view(1, 3, 1, 1)
        x = (x - mean) / std
    if "planes" in batch:
        task = get_task(recipe.data.task)
        planes = {k: v.to(device, non_blocking=True) for k, v in batch["planes"].items()}
        c = task.input_channels(planes, batch.get("info", {}), _options(task, recipe))
        x = torch.cat([x, c.to(x.dtype)], 1)
    if device.type == "cuda":
        x = x.contiguous(memory_format=torch.channels_last)
    return x


_OPTIONS: dict[tuple[str, str], Any] = {}


def _options(task: Task, recipe: Recipe) -> Any:
    import json

    key = (task.name, json.dumps(recipe.task, sort_keys=True, default=str))
    if key not in _OPTIONS:
        _OPTIONS[key] = task.parse_options(recipe.task)
    return _OPTIONS[key]


def epoch_order(n: int, seed: int, epoch: int, rank: int = 0, world: int = 1, shuffle: bool = True) -> list[int]:
    """The items one process sees in one epoch: a seeded permutation, padded to a multiple of ``world``
    (so every DDP rank runs the same number of steps), taken every ``world``-th from ``rank``."""
    order = np.random.default_rng([seed, epoch, 7]).permutation(n) if shuffle else np.arange(n)
    if world > 1:
        pad = (-n) % world
        order = np.concatenate([order, order[:pad]])
        order = order[rank::world]
    return order.tolist()

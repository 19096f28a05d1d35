"""The feature cache: every clip of a dataset encoded once, under ``<dataset>/features/<key>/``.

:func:`cache_key` names an encoder's output (its name and a hash of its resolved config);
:func:`encode_dataset` computes the tokens of every clip of a dataset once, scene by scene,
atomically and resumably; :func:`load_features` reads one scene's tokens back.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from pathlib import Path

import numpy as np

from egomod.encoders.base import VideoEncoder, _canonical_json, _is_int
from egomod.errors import DatasetError, InvalidArgumentError
from egomod.io import atomic_write, git_sha

FEATURES_DIR = "features"
"""Sub-folder of a dataset directory that holds the feature caches."""

FEATURE_DTYPE = np.dtype("<f2")
"""Storage type of cached features: float16 halves the disk and page-cache footprint (a V-JEPA
2 scene of 185 clips is 1.2 GB in float16); :func:`load_features` returns float32."""

META = "meta.json"
META_FORMAT = "egomod.features"
META_VERSION = 1

_FLOAT16_MAX = float(np.finfo(np.float16).max)


def cache_key(encoder: VideoEncoder) -> str:
    """``<name>-<12 hex digits>``: the name and a short SHA-256 of the canonical JSON config.

    Keys listed in the encoder's ``location_keys`` (the V-JEPA 2 ``model_dir``) are left out:
    its weights enter through their fingerprint instead.
    """
    if not isinstance(encoder, VideoEncoder):
        raise InvalidArgumentError(f"cache_key needs a VideoEncoder, got {type(encoder).__name__}")
    digest = hashlib.sha256(_canonical_json(encoder.identity()).encode()).hexdigest()
    return f"{encoder.name}-{digest[:12]}"


# ---------------------------------------------------------------------- the feature cache
def _key_of(encoder_or_key: VideoEncoder | str) -> str:
    if isinstance(encoder_or_key, VideoEncoder):
        return cache_key(encoder_or_key)
    if isinstance(encoder_or_key, str) and encoder_or_key and "/" not in encoder_or_key \
            and encoder_or_key not in (".", ".."):
        return encoder_or_key
    raise InvalidArgumentError(
        f"expected a VideoEncoder or a cache key string, got {encoder_or_key!r}")


def features_dir(dataset_path: str | os.PathLike, encoder_or_key: VideoEncoder | str) -> Path:
    """``<dataset>/features/<cache_key>``, where an encoder's features of a dataset live."""
    return Path(dataset_path) / FEATURES_DIR / _key_of(encoder_or_key)


def _read_meta(out: Path) -> dict | None:
    f = out / META
    if not f.is_file():
        return None
    try:
        meta = json.loads(f.read_text())
    except json.JSONDecodeError as exc:
        raise DatasetError(f"{f}: corrupt feature-cache metadata ({exc}); delete {out}") from exc
    if meta.get("format") != META_FORMAT or meta.get("version") != META_VERSION:
        raise DatasetError(f"{f}: not an egomod feature cache of version {META_VERSION}")
    if meta.get("cache_key") != out.name:
        raise DatasetError(f"{f}: holds cache key {meta.get('cache_key')!r}, not {out.name!r}")
    return meta


def _write_meta(out: Path, meta: dict) -> None:
    with atomic_write(out / META, "w") as fh:
        json.dump(meta, fh, indent=1)
        fh.write("\n")


def _scene_is_current(out: Path, meta: dict, scene: str, shard_sha: str,
                      shape: tuple[int, int, int]) -> bool:
    """The cached features of ``scene`` exist, are complete and match the shard's SHA-256."""
    entry = meta.get("scenes", {}).get(scene)
    if not entry or entry.get("shard_sha256") != shard_sha:
        return False
    if tuple(entry.get("shape", ())) != shape:
        return False
    f = out / entry["file"]
    try:
        return f.stat().st_size == entry["bytes"]
    except (FileNotFoundError, KeyError):
        return False


def _npy_header(shape: tuple[int, ...], dtype: np.dtype) -> bytes:
    import io

    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buf, {"descr": np.lib.format.dtype_to_descr(dtype), "fortran_order": False,
              "shape": tuple(int(s) for s in shape)})
    return buf.getvalue()


def encode_dataset(dataset_path: str | os.PathLike, encoder: VideoEncoder, *,
                   batch_size: int = 16, progress: bool = True, scenes=None) -> Path:
    """Compute ``encoder``'s tokens for every clip of a dataset, once; returns the cache folder.

    Layout: ``<dataset>/features/<cache_key>/`` with one ``<scene>.npy`` per scene, shape
    ``(K, N, D)`` float16 (:data:`FEATURE_DTYPE`), clip ``k`` = sample ``k`` of the scene's
    shard, and ``meta.json`` (the encoder's ``to_dict``, the cache key, the token grid, and
    per scene the shard's SHA-256 from the dataset manifest, the shape and the byte size).

    A scene is (re)computed only when its entry is missing, its file is missing or of the
    wrong size, or the manifest's SHA-256 of its shard changed (the shard was regenerated); a
    second call with the same encoder reads ``meta.json``, stats the files and returns. Files
    are written atomically (streamed batch by batch into a temporary file, then renamed) and
    ``meta.json`` is rewritten after every scene, so a killed run keeps finished scenes.

    Parameters
    ----------
    dataset_path
        A finished dataset folder (:class:`egomod.sim.dataset.Dataset`).
    encoder
        Any :class:`VideoEncoder`; its ``frames`` must equal the dataset's ``clip_frames``.
    batch_size
        Clips per ``encode_batch`` call.
    progress
        Show a ``tqdm`` bar over clips.
    scenes
        Encode only these scenes (default: all of the dataset's).

    Raises
    ------
    DatasetError
        Not a finished dataset, a corrupt cache, or frames the encoder cannot take.
    InvalidArgumentError
        Bad ``batch_size``, not an encoder, or features that are non-finite or beyond the
        float16 range (±65504).

    Notes
    -----
    Under DDP call it on one rank first (then a barrier): the others find the cache complete.
    """
    from egomod.sim.dataset import Dataset

    if not isinstance(encoder, VideoEncoder):
        raise InvalidArgumentError(f"encode_dataset needs a VideoEncoder, got "
                                   f"{type(encoder).__name__}")
    if not (_is_int(batch_size) and batch_size >= 1):
        raise InvalidArgumentError(f"batch_size must be a positive integer, got {batch_size!r}")
    ds = Dataset(dataset_path)
    if ds.config.clip_frames != encoder.frames:
        raise DatasetError(f"{ds.path}: clips have {ds.config.clip_frames} frames, encoder "
                           f"{encoder.name} takes {encoder.frames}")
    key = cache_key(encoder)
    out = ds.path / FEATURES_DIR / key
    meta = _read_meta(out) if out.is_dir() else None
    shards = ds.manifest["shards"]
    n, d = encoder.tokens, encoder.dim
    wanted = ds.scenes if scenes is None else [s for s in ds.scenes if s in set(scenes)]
    todo = [s for s in wanted if meta is None or not _scene_is_current(
        out, meta, s, shards[s]["sha256"], (int(shards[s]["samples"]), n, d))]
    if not todo:
        return out
    out.mkdir(parents=True, exist_ok=True)
    if meta is None:
        meta = {"format": META_FORMAT, "version": META_VERSION, "cache_key": key,
                "scenes": {}}
    meta.update({"encoder": encoder.to_dict(), "grid": encoder.grid, "tokens": n, "dim": d,
                 "dtype": FEATURE_DTYPE.str, "dataset_site": ds.manifest.get("site"),
                 "git_sha": git_sha()})
    _write_meta(out, meta)

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=sum(int(shards[s]["samples"]) for s in todo), unit="clip",
                   desc=f"encode {key}")
    try:
        for scene in todo:
            t0 = time.perf_counter()
            arrays = _load_inputs(ds, scene, encoder.inputs)
            k = len(arrays["frames"]) if "frames" in arrays else len(arrays["frame_poses"])
            if k != int(shards[scene]["samples"]):
                raise DatasetError(f"{ds.path}: shard {scene!r} has {k} clips, the manifest "
                                   f"says {shards[scene]['samples']}")
            path = out / f"{scene}.npy"
            with atomic_write(path) as fh:
                fh.write(_npy_header((k, n, d), FEATURE_DTYPE))
                for i in range(0, k, batch_size):
                    feats = encoder.encode_inputs(  # (b, N, D)
                        {name: v[i:i + batch_size] for name, v in arrays.items()})
                    _check_storable(feats, encoder, scene, i)
                    fh.write(feats.astype(FEATURE_DTYPE).tobytes())
                    if bar is not None:
                        bar.update(len(feats))
            meta["scenes"][scene] = {
                "file": path.name,
                "shard_sha256": shards[scene]["sha256"],
                "samples": k,
                "shape": [k, n, d],
                "bytes": path.stat().st_size,
                "seconds": round(time.perf_counter() - t0, 2),
            }
            _write_meta(out, meta)
    finally:
        if bar is not None:
            bar.close()
    return out


def _load_inputs(ds, scene: str, inputs) -> dict:
    """The shard arrays an encoder reads, per clip: ``ego`` as a list of ``(n_k, 4)`` arrays."""
    keys = [k for k in inputs if k != "ego"] + (["ego", "ego_offsets"] if "ego" in inputs else [])
    try:
        sh = ds.load_shard(scene, keys)
    except DatasetError as exc:
        if "depth" in keys and not ds.config.depth_frames:
            raise DatasetError(f"{exc}; the encoder needs depth images: simulate the dataset "
                               f"with 'depth_frames: true' in its --config") from exc
        if "frame_poses" in keys:  # a dataset made before the shards held it
            raise DatasetError(f"{exc}; the encoder needs {list(inputs)}: regenerate the "
                               f"dataset with this version of egomod simulate") from exc
        raise
    out = {k: sh[k] for k in inputs if k != "ego"}
    if "ego" in inputs:
        off = sh["ego_offsets"]
        out["ego"] = [sh["ego"][off[j]:off[j + 1]] for j in range(len(off) - 1)]
    return out


def _check_storable(feats: np.ndarray, encoder: VideoEncoder, scene: str, start: int) -> None:
    finite = np.isfinite(feats)
    big = float(np.abs(feats[finite]).max()) if finite.any() else 0.0
    if not finite.all() or big > _FLOAT16_MAX:
        raise InvalidArgumentError(
            f"{encoder.name}: features of scene {scene!r} (clips from {start}) are "
            f"{'non-finite' if not finite.all() else f'beyond the float16 range ({big:.3g})'};"
            " they cannot be cached as float16")


def load_features(dataset_path: str | os.PathLike, encoder_or_key: VideoEncoder | str,
                  scene: str, *, mmap: bool = False) -> np.ndarray:
    """The cached tokens of one scene, ``(K, N, D)`` float32 (sample order of the shard).

    Parameters
    ----------
    dataset_path
        The dataset folder.
    encoder_or_key
        The encoder or its :func:`cache_key`.
    scene
        A scene of the dataset.
    mmap
        Return the read-only float16 memory map instead of a float32 copy (for V-JEPA 2
        caches that do not fit in memory as float32).

    Raises
    ------
    DatasetError
        No cache for this encoder, no such scene, or features computed from an older shard
        (run :func:`encode_dataset` again).
    """
    from egomod.sim.dataset import Dataset

    ds = Dataset(dataset_path)
    out = features_dir(ds.path, encoder_or_key)
    meta = _read_meta(out) if out.is_dir() else None
    if meta is None:
        raise DatasetError(f"{ds.path}: no features for encoder {out.name!r} "
                           f"(expected {out / META}); run encode_dataset first")
    if scene not in ds.scenes:
        raise DatasetError(f"{ds.path}: no scene {scene!r} (scenes: {ds.scenes})")
    entry = meta["scenes"].get(scene)
    if entry is None:
        raise DatasetError(f"{out}: no features for scene {scene!r}; run encode_dataset")
    if entry["shard_sha256"] != ds.manifest["shards"][scene]["sha256"]:
        raise DatasetError(f"{out}: features of scene {scene!r} were computed from an older "
                           "shard (SHA-256 differs); run encode_dataset again")
    f = out / entry["file"]
    try:
        arr = np.load(f, mmap_mode="r", allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise DatasetError(f"{f}: cannot read cached features ({exc})") from exc
    if list(arr.shape) != entry["shape"]:
        raise DatasetError(f"{f}: shape {arr.shape}, meta.json says {entry['shape']}")
    return arr if mmap else np.asarray(arr, dtype=np.float32)

"""Chunk manifests of zarr v3 directory stores: a missing or truncated chunk is an error
naming the array and the frame range, never a fill value.

zarr reads an absent chunk file as the array's fill value, so a deleted chunk of tactile
depth silently reads as "no gel" (or as a phantom contact) and a deleted state chunk as
zeros. ``record_chunks`` lists every chunk file a writer produced (size and CRC-32 of the
encoded bytes) and the writer stores that list in the root attribute ``chunk_manifest``;
``chunk_faults`` compares a store on disk with it. Writers also write every chunk, even an
all-fill one (``ARRAY_CONFIG``), so that "absent" always means "lost".
"""

from __future__ import annotations

import json
import os
import zlib
from dataclasses import dataclass
from pathlib import Path

MANIFEST_ATTR = "chunk_manifest"
MANIFEST_VERSION = 1
ARRAY_CONFIG = {"write_empty_chunks": True}  # every chunk on disk: absence means loss
_READ_BLOCK = 1 << 20


def checksum_compressors():
    """The codec chain of every array we write: zstd (zarr's default) with its content
    checksum on, then a CRC-32C of the encoded chunk (zarr v3 ``crc32c`` codec), so a flipped
    or truncated chunk fails to decode instead of decoding to garbage."""
    from zarr.codecs import Crc32cCodec, ZstdCodec

    return (ZstdCodec(level=0, checksum=True), Crc32cCodec())


def _file_crc(path: Path) -> int:
    crc = 0
    with open(path, "rb") as f:
        while block := f.read(_READ_BLOCK):
            crc = zlib.crc32(block, crc)
    return crc


def _array_dirs(store: Path) -> list[Path]:
    """Directories of ``store`` that hold a zarr v3 array (their zarr.json says so)."""
    out = []
    for meta in sorted(store.rglob("zarr.json")):
        try:
            node = json.loads(meta.read_text()).get("node_type")
        except (OSError, ValueError):
            continue
        if node == "array":
            out.append(meta.parent)
    return out


def record_chunks(store: str | os.PathLike, time_axes: dict[str, int] | None = None) -> dict:
    """``{"version", "arrays": {array path: {chunk key: [bytes, crc32]}}, "time_axis": {array
    path: axis}}`` of every chunk file under ``store`` (keys relative to the array, e.g.
    ``c/0/0/0``); ``time_axes`` names the frame axis of the arrays that have one."""
    store = Path(store)
    arrays = {}
    for adir in _array_dirs(store):
        chunks = {}
        for f in sorted(adir.rglob("*")):
            if f.is_file() and f.name != "zarr.json":
                chunks[f.relative_to(adir).as_posix()] = [f.stat().st_size, _file_crc(f)]
        arrays[adir.relative_to(store).as_posix()] = chunks
    # sorted: a caller's set of array names iterates in a per-process hash order, and the manifest's bytes
    # (a store's digest, episodes.format) must not depend on it
    return {"version": MANIFEST_VERSION, "arrays": arrays, "time_axis": dict(sorted((time_axes or {}).items()))}


def write_manifest(store: str | os.PathLike, time_axes: dict[str, int] | None = None) -> dict:
    """Record the chunks of a freshly written store in its root attribute ``chunk_manifest``."""
    import zarr

    manifest = record_chunks(store, time_axes)
    zarr.open_group(str(store), mode="r+").attrs[MANIFEST_ATTR] = manifest
    return manifest


@dataclass(frozen=True)
class ChunkFault:
    array: str  # array path inside the store
    chunk: str  # chunk key, e.g. c/3/0/0
    problem: str  # "missing", "truncated (...)", "modified (...)"
    frames: tuple[int, int] | None  # [start, stop) along axis 0 when the array has one

    def line(self, owner: str) -> str:
        if self.chunk == "zarr.json":
            return (f"{owner}: array '{self.array}': metadata zarr.json {self.problem}; "
                    "expected the array the writer recorded")
        where = f" (frames {self.frames[0]}-{self.frames[1] - 1})" if self.frames else ""
        return (f"{owner}: array '{self.array}': chunk {self.chunk}{where} {self.problem}; "
                "expected the chunk the writer recorded")


def _frame_range(adir: Path, key: str, axis: int | None) -> tuple[int, int] | None:
    """[start, stop) frames of chunk ``key`` along the array's frame ``axis`` (None: no frames)."""
    if axis is None:
        return None
    try:
        meta = json.loads((adir / "zarr.json").read_text())
        length = int(meta["shape"][axis])
        step = int(meta["chunk_grid"]["configuration"]["chunk_shape"][axis])
        index = int(key.split("/")[1 + axis])
    except (OSError, ValueError, KeyError, IndexError, TypeError):
        return None
    start = index * step
    return start, min(start + step, length)


def chunk_faults(store: str | os.PathLike, manifest: dict | None) -> list[ChunkFault]:
    """Every recorded chunk that is absent, shorter or longer, or whose bytes changed."""
    store = Path(store)
    if not isinstance(manifest, dict) or not isinstance(manifest.get("arrays"), dict):
        return [ChunkFault("<root>", "-", f"attribute '{MANIFEST_ATTR}' malformed", None)]
    faults = []
    axes = manifest.get("time_axis", {}) if isinstance(manifest.get("time_axis", {}), dict) else {}
    for array, chunks in sorted(manifest["arrays"].items()):
        adir = store / array
        if not (adir / "zarr.json").is_file():
            faults.append(ChunkFault(array, "zarr.json", "missing (the whole array)", None))
            continue
        for key, (size, crc) in sorted(chunks.items()):
            f = adir / key
            if not f.is_file():
                faults.append(ChunkFault(array, key, "missing", _frame_range(adir, key, axes.get(array))))
                continue
            actual = f.stat().st_size
            if actual != size:
                faults.append(
                    ChunkFault(
                        array,
                        key,
                        f"truncated or padded ({actual} bytes, recorded {size})",
                        _frame_range(adir, key, axes.get(array)),
                    )
                )
            elif _file_crc(f) != crc:
                faults.append(
                    ChunkFault(
                        array,
                        key,
                        "modified (CRC-32 differs from the recorded one)",
                        _frame_range(adir, key, axes.get(array)),
                    )
                )
    return faults


def store_digest(store: str | os.PathLike) -> str:
    """Content fingerprint of a directory store (hex SHA-256): every metadata file (``zarr.json``:
    shapes, dtypes, attributes) and, for a store without a chunk manifest, every chunk file's
    bytes too. A store that carries its manifest is fingerprinted by it (sizes and CRC-32 of
    every chunk, in its root attributes); ``chunk_faults`` ties that record to the bytes."""
    import hashlib

    store = Path(store)
    h = hashlib.sha256()
    root_meta = store / "zarr.json"
    has_manifest = root_meta.is_file() and MANIFEST_ATTR in json.loads(root_meta.read_text()).get("attributes", {})
    for f in sorted(p for p in store.rglob("*") if p.is_file()):
        if f.name != "zarr.json" and has_manifest:
            continue
        h.update(f.relative_to(store).as_posix().encode() + b"\0")
        with open(f, "rb") as fh:
            while block := fh.read(_READ_BLOCK):
                h.update(block)
    return h.hexdigest()


def verify_store(store: str | os.PathLike, owner: str, attrs: dict) -> None:
    """Raise ``ValueError`` (one line: owner, array, chunk, frames) on the first chunk fault of
    a store that carries a manifest; stores written before manifests existed pass."""
    if MANIFEST_ATTR not in attrs:
        return
    faults = chunk_faults(store, attrs[MANIFEST_ATTR])
    if faults:
        more = f" (+{len(faults) - 1} more)" if len(faults) > 1 else ""
        raise ValueError(faults[0].line(owner) + more)

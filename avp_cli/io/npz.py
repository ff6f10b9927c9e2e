"""Arrays + JSON metadata in one .npz (no pickle), written atomically and byte-identically for equal contents.

Every file carries the SHA-256 of its contents (`content_digest`: each array's name, dtype, shape and bytes, and
the metadata's JSON) in its metadata, so that a damaged data byte is refused by name rather than read as another
table. Reading (`read_entries`) trusts nothing before it is checked: each entry's npy header (format version,
dtype, shape) is read first, and its declared size must equal the bytes the entry holds and stay within
`MAX_ENTRY_BYTES` (and all entries within `MAX_TOTAL_BYTES`) before anything is allocated.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import struct
import zipfile
import zlib
from pathlib import Path

import numpy as np

from avp_cli.errors import MAX_SHOWN, UserError

#: the metadata key holding `content_digest`
DIGEST_KEY = "content_sha256"
#: largest array an entry may declare or hold (a small file cannot make a reader allocate more)
MAX_ENTRY_BYTES = 1 << 30
#: largest sum of the entries' sizes
MAX_TOTAL_BYTES = 2 << 30
#: most entries a file may hold
MAX_ENTRIES = 64
#: dtype kinds an entry may have: bool, signed and unsigned integers, floats, unicode (the metadata's JSON)
_KINDS = frozenset("biufU")
#: what reading a damaged or foreign file can raise (truncated, bit-flipped, another format, hand-edited)
NOT_AN_NPZ = (OSError, EOFError, KeyError, ValueError, TypeError, zipfile.BadZipFile, zlib.error, struct.error)


def content_digest(arrays: dict[str, np.ndarray], metadata: dict) -> str:
    """SHA-256 (hex) of each array's name, dtype, shape and C-order bytes, in name order, then of the
    metadata's JSON (sorted keys) without `DIGEST_KEY`."""
    h = hashlib.sha256()
    for name in sorted(arrays):
        arr = np.ascontiguousarray(arrays[name])
        h.update(json.dumps([name, arr.dtype.str, list(arr.shape)]).encode())
        h.update(arr.tobytes())
    meta = {k: v for k, v in metadata.items() if k != DIGEST_KEY}
    h.update(json.dumps(meta, sort_keys=True).encode())
    return h.hexdigest()


def save_npz(path: str | Path, arrays: dict[str, np.ndarray], metadata: dict) -> None:
    """Write `arrays` and `metadata` (JSON, key ``metadata``, with `DIGEST_KEY` added) to `path` atomically
    (`outputs.atomic_output`): stored entries with fixed dates, so equal contents give equal bytes."""
    from avp_cli.io.outputs import atomic_output

    entries = {name: np.ascontiguousarray(a) for name, a in arrays.items()}
    meta = {k: v for k, v in metadata.items() if k != DIGEST_KEY}
    meta[DIGEST_KEY] = content_digest(entries, meta)
    entries["metadata"] = np.array(json.dumps(meta, sort_keys=True))
    with atomic_output(Path(path)) as fh, zipfile.ZipFile(fh, "w", zipfile.ZIP_STORED) as zf:
        for name, arr in entries.items():
            buf = io.BytesIO()
            np.lib.format.write_array(buf, arr, allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.external_attr = 0o644 << 16
            zf.writestr(info, buf.getvalue())


def _read_array(zf: zipfile.ZipFile, name: str, budget: int) -> np.ndarray:
    """Entry ``name.npy`` of `zf`, its header checked before its data is read (ValueError says why)."""
    info = zf.getinfo(f"{name}.npy")  # KeyError when missing
    if info.file_size > MAX_ENTRY_BYTES:
        raise ValueError(f"entry {name}.npy holds {info.file_size:,} bytes (at most {MAX_ENTRY_BYTES:,})")
    with zf.open(info) as fh:
        version = np.lib.format.read_magic(fh)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(fh)
        elif version == (2, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(fh)
        else:
            raise ValueError(f"entry {name}.npy has npy format version {version[0]}.{version[1]} (1.0 or 2.0 read)")
        if dtype.kind not in _KINDS or dtype.hasobject or dtype.fields is not None:
            raise ValueError(f"entry {name}.npy declares dtype {dtype} (only plain numbers, booleans and text)")
        declared = math.prod(shape) * dtype.itemsize  # Python ints: no overflow
        held = info.file_size - fh.tell()
        if declared > min(MAX_ENTRY_BYTES, budget):
            raise ValueError(
                f"entry {name}.npy declares shape {shape} of {dtype} ({declared:,} bytes, at most "
                f"{min(MAX_ENTRY_BYTES, budget):,})"
            )
        if declared != held:
            raise ValueError(f"entry {name}.npy declares {declared:,} bytes of data but holds {held:,}")
        data = fh.read(declared)
        if len(data) != declared or fh.read(1):  # reading to the end checks the entry's CRC
            raise ValueError(f"entry {name}.npy is truncated")
    arr = np.frombuffer(data, dtype=dtype).reshape(shape, order="F" if fortran else "C")
    return np.array(arr, order="C")  # a writable, C-ordered copy


def read_entries(path: str | Path, names: tuple[str, ...], require_digest: bool = True) -> tuple[dict, dict]:
    """The arrays `names` and the metadata of a file written by `save_npz`, each header checked before
    allocation and the contents against their digest (files without one are read only when not
    `require_digest`). Raises one of `NOT_AN_NPZ` saying what is wrong; PermissionError as itself."""
    arrays: dict[str, np.ndarray] = {}
    budget = MAX_TOTAL_BYTES
    with zipfile.ZipFile(path) as zf:
        stored = [n.removesuffix(".npy") for n in zf.namelist() if n.endswith(".npy")]
        if len(stored) > MAX_ENTRIES:
            raise ValueError(f"it holds {len(stored):,} entries (at most {MAX_ENTRIES})")
        for name in dict.fromkeys((*names, "metadata", *stored)):  # the digest covers every entry
            arrays[name] = _read_array(zf, name, budget)
            budget -= arrays[name].nbytes
    raw = arrays.pop("metadata")
    if raw.dtype.kind != "U" or raw.shape != ():
        raise ValueError("its metadata entry is not one JSON text")
    meta = json.loads(str(raw))
    if not isinstance(meta, dict):
        raise ValueError("its metadata is not a JSON object")
    if DIGEST_KEY in meta or require_digest:
        if meta.get(DIGEST_KEY) != content_digest(arrays, meta):
            why = "differ from their SHA-256 (damaged)" if DIGEST_KEY in meta else "carry no SHA-256 (an older file)"
            raise ValueError(f"its contents {why}")
    return {name: arrays[name] for name in names}, meta


def load_npz(path: str | Path, names: tuple[str, ...], what: str) -> tuple[dict[str, np.ndarray], dict]:
    """Read the arrays `names` and the metadata of a file written by `save_npz` (`read_entries`; a file written
    before digests were recorded is read unchecked); a missing, damaged or foreign file raises `UserError`
    saying it is not `what`."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: no such {what}")
    try:
        return read_entries(path, names, require_digest=False)
    except PermissionError:
        raise UserError(f"{path}: cannot read the {what} (permission denied)") from None
    except NOT_AN_NPZ as exc:
        raise UserError(f"{path}: not a {what} ({str(exc)[:MAX_SHOWN]})") from None

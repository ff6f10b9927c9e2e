"""Arrays + JSON metadata in one .npz (no pickle), written atomically and byte-identically for equal contents."""

from __future__ import annotations

import io
import json
import os
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from avp_cli.errors import UserError


def save_npz(path: str | Path, arrays: dict[str, np.ndarray], metadata: dict) -> None:
    """Write `arrays` and `metadata` (JSON, key ``metadata``) to `path` via a temp file + os.replace."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    entries = {name: np.ascontiguousarray(a) for name, a in arrays.items()}
    entries["metadata"] = np.array(json.dumps(metadata, sort_keys=True))
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh, zipfile.ZipFile(fh, "w", zipfile.ZIP_STORED) as zf:
            for name, arr in entries.items():
                buf = io.BytesIO()
                np.lib.format.write_array(buf, arr, allow_pickle=False)
                info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
                info.external_attr = 0o644 << 16
                zf.writestr(info, buf.getvalue())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def load_npz(path: str | Path, names: tuple[str, ...], what: str) -> tuple[dict[str, np.ndarray], dict]:
    """Read the arrays `names` and the metadata of a file written by `save_npz`; a missing or foreign file
    raises `UserError` saying it is not `what`."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: no such {what}")
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {name: z[name] for name in names}
            meta = json.loads(str(z["metadata"]))
    except (OSError, KeyError, ValueError, zipfile.BadZipFile) as exc:
        raise UserError(f"{path}: not a {what} ({exc})") from None
    return arrays, meta

"""Arrays + JSON metadata in one .npz (no pickle), written atomically and byte-identically for equal contents."""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import numpy as np

from avp_cli.errors import UserError


def save_npz(path: str | Path, arrays: dict[str, np.ndarray], metadata: dict) -> None:
    """Write `arrays` and `metadata` (JSON, key ``metadata``) to `path` atomically (`outputs.atomic_output`):
    stored entries with fixed dates, so equal contents give equal bytes."""
    from avp_cli.outputs import atomic_output

    entries = {name: np.ascontiguousarray(a) for name, a in arrays.items()}
    entries["metadata"] = np.array(json.dumps(metadata, sort_keys=True))
    with atomic_output(Path(path)) as fh, zipfile.ZipFile(fh, "w", zipfile.ZIP_STORED) as zf:
        for name, arr in entries.items():
            buf = io.BytesIO()
            np.lib.format.write_array(buf, arr, allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.external_attr = 0o644 << 16
            zf.writestr(info, buf.getvalue())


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

"""The likelihood file: round trip, and every way a file on disk can be unfit — missing, a directory,
unreadable, damaged, hand-edited (NaN weights, wrong shapes, bad covariances) or trained for another
ring — refused with the file and what is wrong (exit 2, nothing written), or retrained by
`avp train-likelihoods --if-needed`."""

from __future__ import annotations

import copy
import hashlib
import io
import json
import random
import struct
import zipfile
import zlib
from pathlib import Path

import numpy as np
import pytest
import yaml
from helpers import ROOT
from typer.testing import CliRunner

from avp_cli.cli.main import app
from avp_cli.config.load import load_config
from avp_cli.errors import UserError
from avp_cli.io import npz
from avp_cli.models import likelihood as lk
from avp_cli.models.likelihood import LikelihoodTable, load_trained
from avp_cli.sensors.synthetic.training import train_likelihoods

ARRAYS = ("floor", "log_weights", "means", "covariances", "periodic")


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """(config path, config, likelihood file, table) of a tiny octagon: 4 viewpoints, 2 components."""
    d = copy.deepcopy(yaml.safe_load((ROOT / "configs" / "octagon.yaml").read_text()))
    d["name"] = "tiny"
    d["viewpoints"]["ring"]["count"] = 4
    d["likelihood"].update(samples=2000, max_components=2)
    work = tmp_path_factory.mktemp("lik")
    cfg_path = work / "tiny.yaml"
    cfg_path.write_text(yaml.safe_dump(d))
    cfg = load_config(cfg_path)
    table = train_likelihoods(cfg)
    path = work / "tiny.npz"
    table.save(path)
    return cfg_path, cfg, path, table


def _entries(table: LikelihoodTable) -> dict[str, np.ndarray]:
    meta = dict(table.metadata, format_version=lk.FORMAT_VERSION)
    meta.update(objects=list(table.objects), features=list(table.features))
    return {**{n: np.array(getattr(table, n)) for n in ARRAYS}, "metadata": meta}


def _edited(table: LikelihoodTable, edit, path: Path) -> Path:
    """`table` written to `path` after `edit` of its entries (`_write`)."""
    entries = _entries(table)
    edit(entries)
    return _write(path, entries)


def _cases(cases: list[tuple]):
    """`pytest.mark.parametrize` of (id, edit, problem) cases."""
    return pytest.mark.parametrize(("edit", "problem"), [c[1:] for c in cases], ids=[c[0] for c in cases])


def _assert_run_trials_refuses(cfg_path: Path, lik: Path, tmp_path: Path, problem: str) -> None:
    """`avp run-trials CONFIG --likelihoods LIK` of one trial into tmp_path/res.csv exits 2 saying `problem`
    (and how to retrain LIK) and writes nothing."""
    before = _files(tmp_path)
    args = ["--likelihoods", str(lik), "--trials", "1", "--out", str(tmp_path / "res.csv")]
    _assert_refused(CliRunner().invoke(app, ["run-trials", str(cfg_path), *args]), cfg_path, lik, problem)
    assert _files(tmp_path) == before


def _assert_refused(res, cfg_path: Path, lik: Path, problem: str) -> None:
    """`res` (a command given `--likelihoods LIK`) exited 2 saying `problem` and how to retrain LIK."""
    assert res.exit_code == 2, res.output
    assert res.stderr == f"error: {problem}; retrain it with: avp train-likelihoods {cfg_path} --out {lik}\n"


def _write(path: Path, entries: dict) -> Path:
    """An .npz with these entries (the metadata dict as JSON, with the SHA-256 of the edited contents, as a
    careful hand-edit would), like `save` but without its other guarantees."""
    arrays = {k: v for k, v in entries.items() if k != "metadata"}
    if "metadata" in entries:
        meta = dict(entries["metadata"])
        meta[npz.DIGEST_KEY] = npz.content_digest(arrays, meta)
        arrays["metadata"] = np.array(json.dumps(meta))
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)
    return path


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _files(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): _sha(p) for p in sorted(folder.rglob("*")) if p.is_file()}


# ---- the file format ----------------------------------------------------------------------------------------
def test_round_trip_keeps_every_array_and_the_metadata(trained, tmp_path):
    _, cfg, _, table = trained
    path = tmp_path / "l.npz"
    table.save(path)
    back = LikelihoodTable.load(path)
    assert back.objects == ("octagon",) and back.features == ("red", "green", "point", "cross")
    for name in ARRAYS:
        np.testing.assert_array_equal(getattr(back, name), getattr(table, name))
    assert back.metadata["likelihoods"] == table.metadata["likelihoods"]
    assert back.metadata["config_hash"] == cfg.likelihood_hash()
    covs = back.covariances
    np.testing.assert_allclose(covs, np.swapaxes(covs, -1, -2))
    assert np.all(np.linalg.eigvalsh(covs) > 0)
    assert np.all((back.means[..., 2] >= 0) & (back.means[..., 2] < 2 * np.pi))
    assert load_trained(cfg, "tiny.yaml", path).metadata == back.metadata


def test_load_refuses_a_missing_file_and_a_foreign_one(tmp_path):
    with pytest.raises(UserError) as err:
        LikelihoodTable.load(tmp_path / "none.npz")
    assert str(err.value) == (
        f"{tmp_path / 'none.npz'}: no such likelihood file (create it with `avp train-likelihoods CONFIG`)"
    )
    bad = tmp_path / "bad.npz"
    bad.write_text("hello")
    with pytest.raises(UserError) as err:
        LikelihoodTable.load(bad)
    assert str(err.value) == f"{bad}: not a likelihood file written by `avp train-likelihoods` (File is not a zip file)"


def test_a_directory_is_named_a_directory_not_missing(tmp_path):
    with pytest.raises(UserError) as err:
        LikelihoodTable.load(tmp_path)
    assert str(err.value) == f"{tmp_path}: is a directory, not a likelihood file"


# ---- hand-edited or damaged files: refused on their own -------------------------------------------------------
def _edit(name, change):
    def apply(entries):
        entries[name] = change(entries[name])

    return apply


def _at(index, value):
    def change(arr):
        arr = arr.copy()
        arr[index] = value
        return arr

    return change


EDITS = [
    (
        "NaN weight",
        _edit("log_weights", _at((0, 1, 0, 0), np.nan)),
        "log_weights is NaN or +inf (only -inf pads) at index (0, 1, 0, 0)",
    ),
    (
        "+inf weight",
        _edit("log_weights", _at((0, 3, 2, 1), np.inf)),
        "log_weights is NaN or +inf (only -inf pads) at index (0, 3, 2, 1)",
    ),
    ("NaN mean", _edit("means", _at((0, 2, 1, 0, 2), np.nan)), "means is not finite at index (0, 2, 1, 0, 2)"),
    (
        "inf covariance",
        _edit("covariances", _at((0, 0, 0, 0, 1, 1), np.inf)),
        "covariances is not finite at index (0, 0, 0, 0)",
    ),
    (
        "asymmetric covariance",
        _edit("covariances", _at((0, 1, 1, 0, 0, 1), 0.3)),
        "covariances is not symmetric at index (0, 1, 1, 0)",
    ),
    (
        "negative variance",
        _edit("covariances", _at((0, 2, 0, 1), np.diag([1.0, -1.0, 1.0]))),
        "covariances is not positive definite at index (0, 2, 0, 1)",
    ),
    ("floor above 1", _edit("floor", _at(2, 1.5)), "floor is outside [0, 1] or NaN at index (2,)"),
    ("NaN floor", _edit("floor", _at(0, np.nan)), "floor is outside [0, 1] or NaN at index (0,)"),
    (
        "means of 3 viewpoints",
        _edit("means", lambda a: a[:, :3]),
        "means has shape (1, 3, 4, 2, 3), expected (1, 4, 4, 2, 3) (1 objects and 4 features named, 2 "
        "components, 3 dims)",
    ),
    (
        "covariances 2-D",
        _edit("covariances", lambda a: a[..., :2, :2]),
        "covariances has shape (1, 4, 4, 2, 2, 2), expected (1, 4, 4, 2, 3, 3) (1 objects and 4 features "
        "named, 2 components, 3 dims)",
    ),
    (
        "log_weights 3-D",
        _edit("log_weights", lambda a: a[0]),
        "log_weights has shape (4, 4, 2), not (objects, viewpoints, features, components)",
    ),
    (
        "two objects named",
        lambda e: e["metadata"].update(objects=["octagon", "hexagon"]),
        "log_weights has shape (1, 4, 4, 2), expected (2, 4, 4, 2) (2 objects and 4 features named, 2 "
        "components, 3 dims)",
    ),
    (
        "integer weights",
        _edit("log_weights", lambda a: np.zeros(a.shape, dtype=int)),
        "log_weights has dtype int64, not float",
    ),
    ("float periodic", _edit("periodic", lambda a: a.astype(float)), "periodic has dtype float64, not bool"),
    ("format version", lambda e: e["metadata"].update(format_version=2), "format_version 2, this avp reads 1"),
    (
        "objects not a list",
        lambda e: e["metadata"].update(objects="octagon"),
        "metadata objects is not a list of names ('octagon')",
    ),
    (
        "empty feature name",
        lambda e: e["metadata"].update(features=["red", "", "point", "cross"]),
        "metadata features is not a list of names (['red', '', 'point', 'cross'])",
    ),
]


@_cases(EDITS)
def test_a_hand_edited_file_is_refused_naming_what_is_wrong(trained, tmp_path, edit, problem):
    path = _edited(trained[3], edit, tmp_path / "edited.npz")
    with pytest.raises(UserError) as err:
        LikelihoodTable.load(path)
    assert str(err.value) == f"{path}: not a valid likelihood file: {problem}"


UNREADABLE = [
    ("missing entry", lambda e: e.pop("means"), "\"There is no item named 'means.npy' in the archive\""),
    ("no metadata", lambda e: e.pop("metadata"), "\"There is no item named 'metadata.npy' in the archive\""),
    ("metadata a list", lambda e: e.update(metadata=[1, 2]), "its metadata is not a JSON object"),
    (
        "pickled array",
        _edit("floor", lambda a: np.array([object()] * 4)),
        "entry floor.npy declares dtype object (only plain numbers, booleans and text)",
    ),
]


@_cases(UNREADABLE)
def test_a_file_of_another_layout_is_refused(trained, tmp_path, edit, problem):
    _, _, _, table = trained
    entries = _entries(table)
    edit(entries)
    path = tmp_path / "other.npz"
    arrays = {k: v for k, v in entries.items() if k != "metadata"}
    if "metadata" in entries:
        arrays["metadata"] = np.array(json.dumps(entries["metadata"]))
    np.savez(path, **arrays, allow_pickle=True) if "pickled" in problem else np.savez(path, **arrays)
    with pytest.raises(UserError) as err:
        LikelihoodTable.load(path)
    assert str(err.value) == f"{path}: not a likelihood file written by `avp train-likelihoods` ({problem})"


def _refused_or_identical(path: Path, table: LikelihoodTable) -> str:
    """ "refused" when loading `path` raises the file's own message, "identical" when it loads to exactly
    `table` (every array, dtype and metadata entry); anything else fails the test."""
    try:
        back = LikelihoodTable.load(path)
    except UserError as err:
        assert str(err).startswith(f"{path}: not a "), str(err)
        return "refused"
    assert (back.objects, back.features) == (table.objects, table.features)
    for name in ARRAYS:
        got, want = getattr(back, name), getattr(table, name)
        assert got.dtype == want.dtype and got.shape == want.shape and got.tobytes() == want.tobytes(), name
    assert back.metadata == LikelihoodTable.load(path.with_name("good.npz")).metadata
    return "identical"


def test_a_damaged_file_is_refused_or_loads_identical_never_another_table(trained, tmp_path):
    # whatever bytes the damage hits (their positions move with the file's length, i.e. with the versions
    # recorded in it): either a clear refusal or exactly the original table, never a traceback or other numbers
    _, _, good, table = trained
    data = good.read_bytes()
    (tmp_path / "good.npz").write_bytes(data)
    rng = random.Random(2008)
    path = tmp_path / "damaged.npz"
    outcomes = []
    for i in range(200):
        damaged = bytearray(data)
        if i % 2:
            damaged = damaged[: rng.randrange(len(data))]
        else:
            for _ in range(rng.randrange(1, 4)):
                damaged[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
        path.write_bytes(bytes(damaged))
        outcomes.append(_refused_or_identical(path, table))
    assert outcomes[1::2] == ["refused"] * 100  # every truncation is refused


def _data_spans(path: Path) -> dict[str, tuple[int, int]]:
    """Each entry's array data as [start, end) byte offsets in the file (after its zip and npy headers)."""
    spans = {}
    raw = path.read_bytes()
    with zipfile.ZipFile(path) as zf:
        for info in zf.infolist():
            name_len, extra_len = struct.unpack("<HH", raw[info.header_offset + 26 : info.header_offset + 30])
            start = info.header_offset + 30 + name_len + extra_len  # the stored .npy
            with zf.open(info) as fh:
                np.lib.format.read_magic(fh)
                np.lib.format.read_array_header_1_0(fh)
                header = fh.tell()
            spans[info.filename] = (start + header, start + info.file_size)
    return spans


def test_a_flipped_data_byte_of_any_entry_is_refused_by_its_sha256(trained, tmp_path):
    # a flip that keeps the npy and zip structure intact (the zip's CRC also changes nothing the reader looks at
    # before the digest) is caught by the contents' SHA-256: first, middle and last data byte of every entry
    _, _, good, _ = trained
    data = good.read_bytes()
    spans = _data_spans(good)
    assert sorted(spans) == sorted(f"{n}.npy" for n in (*ARRAYS, "metadata"))
    path = tmp_path / "flipped.npz"
    for name, (start, end) in spans.items():
        for at in (start, (start + end) // 2, end - 1):
            damaged = bytearray(data)
            damaged[at] ^= 0x10
            path.write_bytes(bytes(damaged))
            _fix_crc(path, name)  # the zip's own CRC agrees again: only the digest can tell
            with pytest.raises(UserError) as err:
                LikelihoodTable.load(path)
            if name == "metadata.npy":  # the JSON itself may break first
                assert str(err.value).startswith(f"{path}: not a likelihood file written by"), str(err.value)
            else:
                assert str(err.value) == (
                    f"{path}: not a likelihood file written by `avp train-likelihoods` (its contents differ from "
                    f"their SHA-256 (damaged))"
                ), (name, at)


def _fix_crc(path: Path, entry: str) -> None:
    """Rewrite the stored CRC-32 of `entry` (local header and central directory) to match its bytes."""
    raw = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as zf:
        info = zf.getinfo(entry)
        name_len, extra_len = struct.unpack("<HH", raw[info.header_offset + 26 : info.header_offset + 30])
        start = info.header_offset + 30 + name_len + extra_len
        crc = zlib.crc32(raw[start : start + info.compress_size])
        old = struct.pack("<I", info.CRC)
    raw[info.header_offset + 14 : info.header_offset + 18] = struct.pack("<I", crc)
    at = _central_entry(raw, entry)
    assert raw[at + 16 : at + 20] == old
    raw[at + 16 : at + 20] = struct.pack("<I", crc)
    path.write_bytes(bytes(raw))


def _central_entry(raw: bytearray, entry: str) -> int:
    """Offset of `entry`'s central-directory record."""
    at = raw.index(b"PK\x01\x02")
    while True:
        name_len, extra_len, comment_len = struct.unpack("<HHH", raw[at + 28 : at + 34])
        if raw[at + 46 : at + 46 + name_len].decode() == entry:
            return at
        at += 46 + name_len + extra_len + comment_len


def test_an_old_file_without_its_sha256_is_refused_and_retrained(trained, tmp_path):
    _, _, good, table = trained
    entries = _entries(table)
    arrays = {k: v for k, v in entries.items() if k != "metadata"}
    meta = {k: v for k, v in entries["metadata"].items() if k != npz.DIGEST_KEY}
    path = tmp_path / "old.npz"
    np.savez(path, **arrays, metadata=np.array(json.dumps(meta)))
    with pytest.raises(UserError) as err:
        LikelihoodTable.load(path)
    assert str(err.value) == (
        f"{path}: not a likelihood file written by `avp train-likelihoods` (its contents carry no SHA-256 "
        f"(an older file))"
    )


def test_an_entry_larger_than_the_limit_is_refused_before_it_is_read(trained, tmp_path, monkeypatch):
    _, _, good, _ = trained
    size = zipfile.ZipFile(good).getinfo("means.npy").file_size
    monkeypatch.setattr(npz, "MAX_ENTRY_BYTES", size - 1)
    with pytest.raises(UserError) as err:
        LikelihoodTable.load(good)
    assert str(err.value) == (
        f"{good}: not a likelihood file written by `avp train-likelihoods` (entry means.npy holds {size:,} bytes "
        f"(at most {size - 1:,}))"
    )


def _bomb(good: Path, path: Path, shape=(10**12,)) -> None:
    """`good` with means.npy's npy header declaring `shape` (float64) over its real, small data."""
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(path, "w", zipfile.ZIP_STORED) as dst:
        for info in src.infolist():
            body = src.read(info)
            if info.filename == "means.npy":
                buf = io.BytesIO()
                np.lib.format.write_array_header_1_0(buf, {"descr": "<f8", "fortran_order": False, "shape": shape})
                with src.open(info) as fh:
                    np.lib.format.read_magic(fh)
                    np.lib.format.read_array_header_1_0(fh)
                    body = buf.getvalue() + fh.read()
            dst.writestr(info, body)


def _refusal(good: Path, path: Path, **bomb) -> str:
    """The message `LikelihoodTable.load` refuses `path` with, `good` rewritten there by `_bomb`."""
    _bomb(good, path, **bomb)
    with pytest.raises(UserError) as err:
        LikelihoodTable.load(path)
    return str(err.value)


def test_a_small_file_declaring_a_huge_array_is_refused_from_its_header(trained, tmp_path):
    _, _, good, _ = trained
    path = tmp_path / "bomb.npz"
    message = _refusal(good, path)
    assert path.stat().st_size < 2 * good.stat().st_size
    assert message == (
        f"{path}: not a likelihood file written by `avp train-likelihoods` (entry means.npy declares shape "
        f"(1000000000000,) of float64 (8,000,000,000,000 bytes, at most {npz.MAX_ENTRY_BYTES:,}))"
    )


def test_run_trials_and_bench_refuse_a_huge_declared_array_and_write_nothing(trained, tmp_path):
    cfg_path, _, good, _ = trained
    lik = tmp_path / "bomb.npz"
    _bomb(good, lik)
    before = _files(tmp_path)
    for command in (
        ["run-trials", str(cfg_path), "--trials", "1", "--out", str(tmp_path / "r.csv")],
        ["bench", str(cfg_path)],
    ):
        res = CliRunner().invoke(app, [*command, "--likelihoods", str(lik)])
        problem = (
            f"{lik}: not a likelihood file written by `avp train-likelihoods` (entry means.npy declares "
            f"shape (1000000000000,) of float64 (8,000,000,000,000 bytes, at most {npz.MAX_ENTRY_BYTES:,}))"
        )
        _assert_refused(res, cfg_path, lik, problem)
    assert _files(tmp_path) == before


def test_an_entry_declaring_other_bytes_than_it_holds_is_refused(trained, tmp_path):
    _, _, good, table = trained
    path = tmp_path / "short.npz"
    n = table.means.size
    assert _refusal(good, path, shape=(n - 1,)) == (
        f"{path}: not a likelihood file written by `avp train-likelihoods` (entry means.npy declares "
        f"{8 * (n - 1):,} bytes of data but holds {8 * n:,})"
    )


def test_an_unreadable_file_says_permission_denied(trained, monkeypatch):
    # the tests run as root, for whom chmod 000 still reads: make the open itself raise as it would
    _, _, good, _ = trained
    real = zipfile.ZipFile

    def guarded(file, *args, **kwargs):
        if Path(file) == good:
            raise PermissionError(13, "Permission denied", str(file))
        return real(file, *args, **kwargs)

    monkeypatch.setattr(zipfile, "ZipFile", guarded)
    with pytest.raises(UserError) as err:
        LikelihoodTable.load(good)
    assert str(err.value) == f"{good}: cannot read the likelihood file (permission denied)"


# ---- sound files that do not fit the config their hash names -------------------------------------------------
def _drop_last_viewpoint(entries):
    for name in ("log_weights", "means", "covariances"):
        entries[name] = entries[name][:, :-1]
    entries["metadata"]["viewpoints"] = entries["metadata"]["viewpoints"][:-1]


MISFITS = [
    (
        "a viewpoint fewer",
        _drop_last_viewpoint,
        "1 × 3 × 4 × 2 (objects × viewpoints × features × components) in 3 dims, the config needs 1 × 4 × 4 × 2 in 3",
    ),
    (
        "another object",
        lambda e: e["metadata"].update(objects=["hexagon"]),
        "objects ['hexagon'], the config has ['octagon']",
    ),
    (
        "features reordered",
        lambda e: e["metadata"].update(features=["green", "red", "point", "cross"]),
        "features ['green', 'red', 'point', 'cross'], the config has ['red', 'green', 'point', 'cross']",
    ),
    (
        "other floors",
        _edit("floor", lambda a: np.full_like(a, 0.1)),
        "floor [0.1, 0.1, 0.1, 0.1], the sensors' false-positive probabilities [0.05, 0.05, 0.05, 0.05]",
    ),
    (
        "viewpoints moved",
        lambda e: e["metadata"].update(viewpoints=[[2 * x, 2 * y, h] for x, y, h in e["metadata"]["viewpoints"]]),
        "its metadata viewpoints are not the config's viewpoint ring",
    ),
]


@_cases(MISFITS)
def test_right_hash_but_not_fitting_the_config_is_refused_by_run_trials(trained, tmp_path, edit, problem):
    cfg_path, _, _, table = trained
    lik = _edited(table, edit, tmp_path / "edited.npz")
    LikelihoodTable.load(lik)  # sound on its own
    why = f"likelihood file {lik} does not fit the config its hash names (edited or damaged?): {problem}"
    _assert_run_trials_refuses(cfg_path, lik, tmp_path, why)


def test_run_trials_refuses_a_nan_weight_file_with_the_right_hash_and_writes_nothing(trained, tmp_path):
    cfg_path, cfg, _, table = trained
    lik = _edited(table, _edit("log_weights", _at((0, 0, 1, 0), np.nan)), tmp_path / "nan.npz")
    assert table.metadata["config_hash"] == cfg.likelihood_hash()
    problem = f"{lik}: not a valid likelihood file: log_weights is NaN or +inf (only -inf pads) at index (0, 0, 1, 0)"
    _assert_run_trials_refuses(cfg_path, lik, tmp_path, problem)


def test_a_directory_as_likelihoods_is_reported_as_a_directory(trained, tmp_path):
    cfg_path, _, _, _ = trained
    folder = tmp_path / "likelihoods"
    folder.mkdir()
    for command in (["run-trials", str(cfg_path), "--out", str(tmp_path / "r.csv")], ["bench", str(cfg_path)]):
        res = CliRunner().invoke(app, [*command, "--likelihoods", str(folder)])
        assert res.exit_code == 2
        assert res.stderr == f"error: likelihood file {folder} is a directory, not a likelihood file\n"
    assert _files(tmp_path) == {}


# ---- --if-needed retrains what it cannot use ---------------------------------------------------------------
def _truncated(good: Path, path: Path) -> None:
    path.write_bytes(good.read_bytes()[: len(good.read_bytes()) // 2])


def _nan_weight(good: Path, path: Path) -> None:
    _edited(LikelihoodTable.load(good), _edit("log_weights", _at((0, 0, 0, 0), np.nan)), path)


def _misfit(good: Path, path: Path) -> None:
    _edited(LikelihoodTable.load(good), _drop_last_viewpoint, path)


RETRAIN = [
    (
        "garbage",
        lambda good, path: path.write_text("not a zip"),
        "cannot be read (not a likelihood file written by `avp train-likelihoods` (File is not a zip file))",
    ),
    ("truncated", _truncated, "cannot be read (not a likelihood file written by `avp train-likelihoods` ("),
    (
        "NaN weight",
        _nan_weight,
        "cannot be read (not a valid likelihood file: log_weights is NaN or +inf (only -inf pads) at index "
        "(0, 0, 0, 0))",
    ),
    (
        "declaring a huge array",
        _bomb,
        "cannot be read (not a likelihood file written by `avp train-likelihoods` (entry means.npy declares shape "
        "(1000000000000,) of float64",
    ),
    (
        "wrong shapes",
        _misfit,
        "does not fit the config (1 × 3 × 4 × 2 (objects × viewpoints × features × "
        "components) in 3 dims, the config needs 1 × 4 × 4 × 2 in 3)",
    ),
]


@pytest.mark.parametrize(("damage", "reason"), [r[1:] for r in RETRAIN], ids=[r[0] for r in RETRAIN])
def test_if_needed_retrains_a_file_it_cannot_use_and_says_why(trained, tmp_path, damage, reason):
    cfg_path, cfg, good, _ = trained
    out = tmp_path / "tiny.npz"
    damage(good, out)
    res = CliRunner().invoke(app, ["train-likelihoods", str(cfg_path), "--out", str(out), "--if-needed"])
    assert res.exit_code == 0, res.output
    assert f"{out} {reason}" in res.stderr and res.stderr.count(": retraining\n") == 1
    assert out.read_bytes() == good.read_bytes()  # the same training as the good file, byte for byte
    load_trained(cfg, cfg_path, out)
    res = CliRunner().invoke(app, ["train-likelihoods", str(cfg_path), "--out", str(out), "--if-needed"])
    assert res.exit_code == 0 and "is up to date" in res.stderr

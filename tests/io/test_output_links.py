"""Output paths the policy (`avp_cli.io.outputs`) refuses before anything is written: a symbolic link as the
output itself (results, files beside them, steps, likelihood file, report files; with --force too), a `..`
after a folder that does not exist, a path ending in `/`; and the free-space message, in bytes.

Every refusal: exit 2, the exact message, no file changed (sha256 of every file under the working directory and
of the link's target outside it), the link still a link."""

from __future__ import annotations

import errno
import os
import shutil
from pathlib import Path

import pytest
import typer
from helpers.commands import RUN, SWEEP, assert_refused
from helpers.tiny_run import digest, listing, tree_digests
from typer.testing import CliRunner

from avp_cli.cli.main import app
from avp_cli.io import outputs

cli = CliRunner()
LINK = "outputs are never written through a link (remove the link or give another file name)"


@pytest.fixture
def elsewhere(tmp_path_factory) -> Path:
    """A file outside the working directory, that a link points to."""
    path = tmp_path_factory.mktemp("elsewhere") / "precious.csv"
    path.write_text("a file of the user's, elsewhere\n")
    return path


# ------------------------------------------------------------------------------------------------ links


@pytest.mark.parametrize(
    "link, args, label",
    [
        ("link.csv", [*RUN, "--out", "link.csv", "--force"], "--out link.csv"),
        ("link.csv", [*RUN, "--out", "link.csv", "--resume"], "--out link.csv"),
        (
            "results/tiny.csv.provenance.json",
            [*RUN, "--force"],
            "the run's provenance record results/tiny.csv.provenance.json",
        ),
        ("results/tiny.csv.config.yaml", [*RUN, "--force"], "the run's resolved config results/tiny.csv.config.yaml"),
        ("s.csv", [*RUN, "--steps", "s.csv", "--force"], "--steps s.csv"),
        ("sw.csv", [*SWEEP, "--out", "sw.csv", "--force"], "--out sw.csv"),
        ("sw.csv.config.yaml", [*SWEEP, "--out", "sw.csv", "--force"], "a file beside --out sw.csv.config.yaml"),
        ("lik.npz", ["train-likelihoods", "tiny.yaml", "--out", "lik.npz", "--force"], "--out lik.npz"),
        (
            "rep/table1.md",
            ["report", "data/r.csv", "--out", "rep", "--force"],
            "the file written into --out rep/table1.md",
        ),
    ],
    ids=[
        "run --out",
        "run --out --resume",
        "provenance",
        "resolved config",
        "steps",
        "sweep --out",
        "sweep sidecar",
        "train --out",
        "report --out file",
    ],
)
def test_an_output_that_is_a_link_is_refused_and_its_target_kept(
    tiny_dir, tiny_reference, elsewhere, link, args, label
):
    (tiny_dir / "results").mkdir()
    (tiny_dir / "rep").mkdir()
    shutil.copy(tiny_reference[0], tiny_dir / "data" / "r.csv")  # the input of `report`
    (tiny_dir / link).symlink_to(elsewhere)
    assert_refused(tiny_dir, args, f"{label} is a symbolic link to {elsewhere}; {LINK}", outside=elsewhere)
    assert os.readlink(tiny_dir / link) == str(elsewhere)


def test_a_linked_folder_above_the_output_is_followed(tiny_dir, tmp_path_factory):
    """Only the last component of an output path is refused as a link: `results` may be a link to a folder."""
    real = tmp_path_factory.mktemp("real_results")
    (tiny_dir / "results").symlink_to(real)
    res = cli.invoke(app, RUN)
    assert res.exit_code == 0, res.output
    assert listing(real) == {"tiny.csv", "tiny.csv.config.yaml", "tiny.csv.provenance.json"}
    assert (tiny_dir / "results").is_symlink()


def test_an_append_never_follows_a_link_made_after_the_checks(tiny_dir, elsewhere, monkeypatch):
    """The results file is opened without following a link (ELOOP), also if one appears after the policy's
    checks: the run stops, naming the file, and the link's target is untouched."""
    from avp_cli.config.load import load_config
    from avp_cli.run import runner

    plan = runner.prepare(
        load_config("tiny.yaml"), Path("data/likelihoods/tiny.npz"), trials=1, workers=1, out=Path("r.csv")
    )
    before = digest(elsewhere)
    real_start = runner.Execution.start

    def start_then_link(self):
        real_start(self)
        os.replace("r.csv", "r.old")
        os.symlink(elsewhere, "r.csv")

    monkeypatch.setattr(runner.Execution, "start", start_then_link)
    with pytest.raises(runner.WriteFailed) as exc:
        runner.execute(plan)
    assert exc.value.path == Path("r.csv") and exc.value.cause.errno == errno.ELOOP
    assert digest(elsewhere) == before and os.readlink("r.csv") == str(elsewhere)


# ------------------------------------------------------------------------------------------------ paths


def test_a_dotdot_after_a_missing_folder_is_refused_before_any_trial(tiny_dir):
    (tiny_dir / "out").mkdir()
    assert_refused(
        tiny_dir,
        [*RUN, "--out", "out/missing/../x.csv"],
        "--out out/missing/../x.csv: out/missing does not exist, so the .. after it cannot be followed "
        "(create out/missing first, or give the path without ..)",
    )
    assert listing(tiny_dir / "out") == set()


def test_a_dotdot_after_an_existing_folder_is_followed(tiny_dir):
    (tiny_dir / "out" / "here").mkdir(parents=True)
    res = cli.invoke(app, [*RUN, "--out", "out/here/../x.csv"])
    assert res.exit_code == 0, res.output
    assert listing(tiny_dir / "out") == {"here", "x.csv", "x.csv.config.yaml", "x.csv.provenance.json"}


@pytest.mark.parametrize(
    "text, end, stem",
    [("out/trailing/", "/", "out/trailing"), ("r.csv/", "/", "r.csv"), ("out//", "/", "out"), ("out/.", "/.", "out")],
)
def test_a_file_option_ending_in_a_slash_is_a_folder_and_refused(text, end, stem):
    with pytest.raises(typer.BadParameter) as exc:
        outputs.file_option(text)
    assert str(exc.value) == f"{text} ends with {end}, which names a folder; give a file name, e.g. {stem}/results.csv"
    assert outputs.file_option(stem) == Path(stem)
    assert outputs.file_option("/") == Path("/")  # the root: refused by the policy, as a directory


@pytest.mark.parametrize(
    ("args", "option"),
    [
        ([*RUN, "--out", "out/trailing/"], "--out"),
        ([*RUN, "--steps", "out/trailing/"], "--steps"),
        ([*SWEEP, "--out", "out/trailing/"], "--out"),
        (["train-likelihoods", "tiny.yaml", "--out", "out/trailing/"], "--out"),
    ],
    ids=["run --out", "run --steps", "sweep --out", "train --out"],
)
def test_a_trailing_slash_names_a_folder_and_is_refused(tiny_dir, args, option):
    (tiny_dir / "out").mkdir()
    before = tree_digests(tiny_dir)
    res = cli.invoke(app, args)
    assert res.exit_code == 2
    shown = " ".join(res.stderr.replace("│", " ").split())  # the usage error's box, unwrapped
    assert (
        f"Invalid value for '{option}': out/trailing/ ends with /, which names a folder; give a file name, e.g. "
        "out/trailing/results.csv"
    ) in shown
    assert tree_digests(tiny_dir) == before


def test_free_space_is_shown_in_bytes_that_show_the_difference(tiny_dir, monkeypatch):
    """Free space just under what is needed: both numbers exact (with thousands separators), not both '1 MB'."""
    real = shutil.disk_usage
    need = outputs.MIN_FREE_BYTES + 2 * (2 * 4) * 200  # 2 trials × 4 (strategy, threshold), 200 bytes a row
    monkeypatch.setattr(outputs.shutil, "disk_usage", lambda p: real(p)._replace(free=need - 1))
    assert_refused(
        tiny_dir,
        RUN,
        f"--out results/tiny.csv: only {need - 1:,} bytes free on the file system of "
        f"{tiny_dir}; writing needs at least {need:,} bytes",
    )
    assert f"{need - 1:,}" == "1,051,775"
    monkeypatch.setattr(outputs.shutil, "disk_usage", lambda p: real(p)._replace(free=need))
    assert cli.invoke(app, RUN).exit_code == 0

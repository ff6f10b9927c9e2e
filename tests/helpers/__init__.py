"""Helpers shared by the tests (importable as `helpers.*`: pytest puts `tests/` on the path, pyproject's
`pythonpath`): the repository's root, small trained runs, generated problems and reference models."""

from pathlib import Path

#: the repository's root (configs/, benchmarks/, Makefile)
ROOT = Path(__file__).resolve().parents[2]
#: recorded data the tests read (tests/data)
DATA = ROOT / "tests" / "data"

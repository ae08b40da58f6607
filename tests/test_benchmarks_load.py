"""Every script in benchmarks/ imports against the current package (the docs quote their
commands; an import that does not resolve would otherwise show only when someone runs one) and
has a command-line entry point."""

from __future__ import annotations

import sys

import pytest
from benchmark_scripts import BENCHMARKS, load_benchmark

SCRIPTS = sorted(p.stem for p in BENCHMARKS.glob("*.py"))


def test_there_are_benchmarks() -> None:
    assert len(SCRIPTS) >= 10


@pytest.mark.parametrize("name", SCRIPTS)
def test_benchmark_script_loads(name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    # run as `python benchmarks/NAME.py`, a script finds its sibling scripts on sys.path
    monkeypatch.setattr(sys, "path", [str(BENCHMARKS), *sys.path])
    mod = load_benchmark(name)
    assert callable(getattr(mod, "main", None)), f"benchmarks/{name}.py has no main()"

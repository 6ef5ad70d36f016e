"""Execute every design-study notebook (jupytext percent scripts in notebooks/) so none can rot.

Each ``notebooks/*.py`` is the source of truth, paired with a ``.ipynb`` of the same name; the
test converts the script, runs it in a fresh kernel with ``EHA_QUICK=1`` (short horizons, fewer
cases; each notebook reads it) and fails on any cell error. It also checks that the paired
``.ipynb`` holds the same code as the script, so the two cannot drift apart.
"""

from pathlib import Path

import pytest

jupytext = pytest.importorskip("jupytext")
nbclient = pytest.importorskip("nbclient")

NOTEBOOKS = sorted((Path(__file__).resolve().parent.parent / "notebooks").glob("*.py"))


def _code_cells(nb):
    return [c.source.strip() for c in nb.cells if c.cell_type == "code"]


def test_the_six_design_studies_are_there():
    assert len(NOTEBOOKS) >= 6, [p.name for p in NOTEBOOKS]
    assert any(p.name == "06_monte_carlo_yield.py" for p in NOTEBOOKS)


@pytest.mark.parametrize("script", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_is_paired(script):
    paired = script.with_suffix(".ipynb")
    assert paired.is_file(), f"{paired.name} missing: run `jupytext --sync {script.name}`"
    assert _code_cells(jupytext.read(script)) == _code_cells(jupytext.read(paired))


@pytest.mark.parametrize("script", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_executes(script, tmp_path, monkeypatch):
    monkeypatch.setenv("EHA_QUICK", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = jupytext.read(script)
    client = nbclient.NotebookClient(
        nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    )
    client.execute()  # the kernel inherits EHA_QUICK from this process

"""The README's Python API snippet runs as written and its comments are true."""

from __future__ import annotations

import contextlib
import io
import os
import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

README = Path(__file__).resolve().parent.parent / "README.md"


def test_api_snippet_runs_and_prints_what_it_says(tmp_path):
    text = README.read_text()
    block = re.search(r"## Python API\s+```python\n(.*?)```", text, re.S).group(1)
    out = io.StringIO()
    cwd = os.getcwd()
    try:
        os.chdir(tmp_path)  # the snippet writes run.csv
        with contextlib.redirect_stdout(out):
            exec(compile(block, "README.md", "exec"), {})
    finally:
        os.chdir(cwd)
    lines = out.getvalue().splitlines()
    # the comment says "failed required checks; [] = pass": the printed list is exactly the
    # required checks that fail, i.e. what makes `eha-design check` exit 1 (advisory "warn"
    # results are not in it)
    from eha_design.checks import check_design
    from eha_design.design import design_for
    from eha_design.params import load_model

    model = load_model("wang2021")
    results = check_design(model, design_for(model))
    required_failed = [r.name for r in results if r.required and not r.passed]
    assert lines[1] == str(required_failed)
    assert (tmp_path / "run.csv").is_file()


def test_readme_cites_only_its_own_documents():
    text = README.read_text()
    assert "SPEC" not in text and "../shared" not in text
    for target in re.findall(r"\]\(([^)#]+)\)", text):
        if not target.startswith("http"):
            assert (README.parent / target).exists(), target


def test_every_generated_block_has_its_generator():
    """Each ``<!-- readme_numbers.py: NAME -->`` block of the README is one that
    ``benchmarks/readme_numbers.py`` regenerates (and it regenerates no block the README
    lacks), so no computed table can be left without the command that rewrites it."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "readme_numbers", README.parent / "benchmarks" / "readme_numbers.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    text = README.read_text()
    blocks = [m.group(1) for m in mod.BEGIN.finditer(text)]
    assert sorted(blocks) == sorted(mod.BLOCKS), (blocks, mod.BLOCKS)
    # every opened block is closed: as many markers of each kind
    assert text.count("<!-- readme_numbers.py: ") == text.count("<!-- /readme_numbers.py -->")

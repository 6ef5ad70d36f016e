"""Regenerate the computed blocks of README.md: the study's tables, the check table, the model
family's hydraulic modes and the substep counts.

Each block sits between ``<!-- readme_numbers.py: NAME -->`` and ``<!-- /readme_numbers.py -->``
in README.md and is rewritten from what these commands print (nothing is typed by hand):

- ``study-steps``, ``study-claims``, ``study-variants``, ``study-tracking``: the tables of
  ``eha-design reproduce --out DIR`` (the full study on wang2021), copied from its
  ``report.md``; ``docs/fig_step_50mm.png`` is copied from ``DIR``;
- ``check-notes``: the paper design's Ms (:func:`eha_design.verify.checks.check_design` on
  :func:`eha_design.tuning.defaults.paper_design`, as the study's section 3) and the cascade
  law's Ms by the second route, :func:`eha_design.controller.cascade_design.loop_analysis`;
- ``family``: ``eha-design info NAME --json`` (``hydraulic_natural_frequency_rad_s``);
- ``substeps``: :func:`eha_design.sim.run.substeps_for` and the fastest eigenvalue
  (:func:`eha_design.sim.run.continuous_eigenvalues`) on the default designs.

The README's other numbers name their own command where they stand (the check table
``bench_check.py``, ``bench_controllers.py``, the Speed section's ``bench_simulate.py`` /
``bench_sweep.py``).

Usage::

    .venv/bin/python benchmarks/readme_numbers.py            # rewrite README.md (~1-2 min)
    .venv/bin/python benchmarks/readme_numbers.py --check    # diff only; exit 1 if stale
    .venv/bin/python benchmarks/readme_numbers.py --only check,family
"""

from __future__ import annotations

import argparse
import difflib
import json
import re
import shutil
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
BEGIN = re.compile(r"<!-- readme_numbers\.py: ([a-z-]+) -->\n(.*?)<!-- /readme_numbers\.py -->",
                   re.S)
#: The study's tables in the README: block name -> first header cells in report.md.
STUDY_TABLES = {"study-steps": "| step | controller |", "study-claims": "| claim of the paper |",
                "study-variants": "| variant |", "study-tracking": "| tracking |"}
#: Every block this script writes (main() regenerates each one).
BLOCKS = (*STUDY_TABLES, "check-notes", "family", "substeps")


def eha(*args: str) -> str:
    """stdout of ``eha-design ARGS`` run with this interpreter (stderr passed through)."""
    r = subprocess.run([sys.executable, "-m", "eha_design", *args], capture_output=True,
                       text=True, cwd=ROOT)
    sys.stderr.write(r.stderr)
    if r.returncode not in (0, 1):  # check exits 1 when a design fails: still a result
        raise SystemExit(f"eha-design {' '.join(args)} failed ({r.returncode})")
    return r.stdout


def _table(md: str, head: str) -> str:
    start = md.index("\n" + head) + 1
    end = md.find("\n\n", start)
    return md[start:end if end > 0 else None].rstrip("\n") + "\n"


def study_blocks(out: Path) -> dict[str, str]:
    eha("reproduce", "--out", str(out), "--force")
    md = (out / "report.md").read_text()
    shutil.copy(out / "fig_step_50mm.png", ROOT / "docs" / "fig_step_50mm.png")
    return {name: _table(md, head) for name, head in STUDY_TABLES.items()}


def _ms(rows, controller: str) -> float:
    return next(r.value for r in rows
                if r.name.startswith(f"closed loop ({controller}): input sensitivity peak Ms"))


def check_notes_block() -> str:
    from eha_design import check_design, design_for, load_model
    from eha_design.controller.cascade_design import loop_analysis
    from eha_design.tuning.defaults import paper_design

    model = load_model("wang2021")
    paper = check_design(model, paper_design(model))
    default = design_for(model)
    ours = check_design(model, default)
    second = loop_analysis(model, model, default, "dvsmc").ms
    return textwrap.fill(
        f"The paper's laws with the ESO (the study's design, section 3 of its report) have "
        f"Ms {_ms(paper, 'smc'):.3g} (SMC) and {_ms(paper, 'dvsmc'):.3g} (DV-SMC) on "
        f"wang2021. The cascade law's Ms on wang2021 (DV-SMC) is {_ms(ours, 'dvsmc'):.3g} by "
        f"the check's whole-graph linearisation and {second:.3g} by the second route, "
        "`controller.cascade_design.loop_analysis` (the exact ZOH of the linear cascade, "
        "no RK4, no limits).", width=95) + "\n"


def family_block(current: str) -> str:
    rows = current.splitlines()
    out = rows[:2]
    for row in rows[2:]:
        cells = row.split(" | ")
        name = cells[0].strip("| `")
        w = json.loads(eha("info", name, "--json"))["derived"].get(
            "hydraulic_natural_frequency_rad_s")
        unreachable = name == "wang2021_as_printed"  # no step reachable: no mode is quoted
        cells[-1] = "– |" if unreachable or w is None else f"{w:.0f} |"
        out.append(" | ".join(cells))
    return "\n".join(out) + "\n"


def substeps_block() -> str:
    import numpy as np

    from eha_design import design_for, load_model
    from eha_design.sim.run import continuous_eigenvalues, substeps_for

    parts = []
    for name in ("wang2021", "aerospace_fcs_20kn"):
        model = load_model(name)
        design = design_for(model)
        lam = float(np.abs(continuous_eigenvalues(model, design)).max())
        parts.append(f"`{name}` |lambda_max| = {lam:.0f} rad/s, "
                     f"{substeps_for(model, design)} substeps")
    return textwrap.fill("; ".join(parts) + ".", width=95) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="print the diff; exit 1 if stale")
    ap.add_argument("--only", default=None, help="comma-separated block names")
    ap.add_argument("--out", default=None, help="folder for the study (default: a temporary)")
    args = ap.parse_args(argv)
    text = README.read_text()
    present = [m.group(1) for m in BEGIN.finditer(text)]
    wanted = set(args.only.split(",")) if args.only else set(present)
    new: dict[str, str] = {}
    if wanted & set(STUDY_TABLES):
        with tempfile.TemporaryDirectory() as tmp:
            new.update(study_blocks(Path(args.out) if args.out else Path(tmp) / "study"))
    if "check-notes" in wanted:
        new["check-notes"] = check_notes_block()
    if "family" in wanted:
        new["family"] = family_block(dict((m.group(1), m.group(2))
                                          for m in BEGIN.finditer(text))["family"])
    if "substeps" in wanted:
        new["substeps"] = substeps_block()
    missing, unknown = wanted - set(present), set(present) - set(BLOCKS)
    if missing or unknown:
        raise SystemExit(f"README.md lacks the blocks {sorted(missing)} / has blocks no "
                         f"generator writes {sorted(unknown)}")
    assert set(new) == wanted, sorted(wanted - set(new))  # every block asked for was made

    def put(m):
        name = m.group(1)
        body = new.get(name, m.group(2)) if name in wanted else m.group(2)
        return f"<!-- readme_numbers.py: {name} -->\n{body}<!-- /readme_numbers.py -->"

    updated = BEGIN.sub(put, text)
    if updated == text:
        print("README.md: every regenerated block is current")
        return 0
    diff = difflib.unified_diff(text.splitlines(True), updated.splitlines(True), "README.md",
                                "README.md (regenerated)")
    sys.stdout.writelines(diff)
    if args.check:
        return 1
    README.write_text(updated)
    print("README.md rewritten")
    return 0


if __name__ == "__main__":
    sys.exit(main())

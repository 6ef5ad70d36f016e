"""Hostile inputs: model and design files as an attacker or a careless colleague writes them.

Every case must end with exit 0 or a one-line error (exit 2) naming the file or option, never a
traceback, a signal or a silently wrong result; code exported from a hostile name must compile
(``gcc -std=c99 -Wall -Wextra -Werror``) or import, and do nothing but compute. Most cases run
the command line in-process (``eha_design.cli.main``); a few run ``python -m eha_design`` in a
subprocess to see the real exit status and stderr.
"""

from __future__ import annotations

import ast
import dataclasses
import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from eha_design import export as ex
from eha_design.cli import main
from eha_design.design import _toml_value, design_for
from eha_design.errors import ParameterError
from eha_design.params import MODELS_DIR, load_model
from eha_design.sanitize import c_comment_text, docstring_text, identifier, system_name

REPO = Path(__file__).resolve().parent.parent
BASE = tomllib.loads((MODELS_DIR / "wang2021.toml").read_text())
GCC = shutil.which("gcc") or shutil.which("cc")

#: Names that must load and then travel safely into every output.
HOSTILE_NAMES = {
    "dots": "Li et al. 2018 EHA v1.2",
    "py_docstring_injection": 'x"""\nimport sys; sys.stderr.write("INJECTED\\n")\n"""'
                              .replace("\n", " "),
    "py_single_quote": "x'''; import os; os.system('echo INJECTED'); '''",
    "c_comment_terminator": "x */ #error injected_via_name /*",
    "c_line_splice_trigraph": "x ??/ \\ */ int injected = 1; /*",
    "backslash_N": "Tank \\N{BULLET} model \\x41 \\u0041 \\",
    "unicode": "Ünïcødé ⚙ 液压 🚀 \u202eevil\u202c",
    "mathtext": "cost $5 and $\\frac{a}{",
    "html_markdown": "<script>alert(1)</script> | **bold** `code` [x](javascript:1)",
    "shell": "$(touch /tmp/eha_injected) `id`; rm -rf ~",
    "long_200": "L" * 200,
}

#: Names that must be refused with a one-line error naming meta.name.
REFUSED_NAMES = {
    "nul": "a\x00b",
    "newline": "first\nsecond",
    "escape_sequence": "\x1b[2J\x1b[31mred",
    "ten_kilobytes": "N" * 10_000,
    "empty": "  ",
}


def dump_toml(data: dict) -> str:
    """A minimal TOML writer for model files (tables, numbers, strings, bools, lists)."""
    lines: list[str] = []

    def value(v):
        if isinstance(v, str):
            return _toml_value(v)
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return repr(v)

    def table(prefix: str, d: dict):
        scalars = {k: v for k, v in d.items() if not isinstance(v, dict)}
        if prefix:
            lines.append(f"[{prefix}]")
        lines.extend(f"{json.dumps(k)} = {value(v)}" for k, v in scalars.items())
        lines.append("")
        for k, v in d.items():
            if isinstance(v, dict):
                table(f"{prefix}.{json.dumps(k)}" if prefix else json.dumps(k), v)

    table("", data)
    return "\n".join(lines)


def write_model(tmp_path: Path, file: str = "m.toml", **changes) -> Path:
    """The default model with ``changes`` ({"meta.name": ..., "motor": {...}, "design": 5}); a
    value of None removes the key."""
    data = json.loads(json.dumps(BASE))
    for key, v in changes.items():
        section, _, attr = key.partition("__")
        target = data
        if attr:
            target = data.setdefault(section, {})
            key = attr
        if v is None:
            target.pop(key, None)
        else:
            target[key] = v
    path = tmp_path / file
    path.write_text(dump_toml(data))
    return path


def run_cli(argv, capsys) -> tuple[int, str, str]:
    """``eha-design ARGV`` in-process: (exit status, stdout, stderr)."""
    try:
        code = main([str(a) for a in argv])
    except SystemExit as exc:  # argparse errors
        code = exc.code
    out = capsys.readouterr()
    return code, out.out, out.err


def assert_one_line_error(code, err, *names):
    """Exit 2 and one stderr line naming each of ``names``; no traceback."""
    assert code == 2, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for n in names:
        assert n in lines[0], (n, lines[0])


@pytest.fixture(scope="module")
def design(model):
    """One design for every hostile model: the default design depends on the values only."""
    return design_for(model)


@pytest.fixture(scope="module")
def design_file(tmp_path_factory, design):
    path = tmp_path_factory.mktemp("design") / "design.toml"
    design.write(path)
    return path


@pytest.fixture(scope="module")
def functions(model, design):
    """Every exported function of the default design: the laws, the ESO and the cascade law's
    steps (codegen/cascade.py), so that hostile text is tried on every generated file part."""
    fns = ex.all_functions(model, design)
    assert any(isinstance(f, ex.CascadeExport) for f in fns)  # the default law is "cascade"
    return fns


# --------------------------------------------------------------------------- sanitisers


@pytest.mark.parametrize("text", [*HOSTILE_NAMES.values(), *REFUSED_NAMES.values(), "*/*/",
                                  "/*/", "*//**/", "???/", "\\\n*/"])
def test_sanitised_texts_cannot_end_their_construct(text):
    c = c_comment_text(text)
    assert "*/" not in c and "/*" not in c and "??" not in c and "\\" not in c
    assert c.isascii() and c.isprintable()
    d = docstring_text(text)
    assert '"' not in d and "\\" not in d and d.isascii() and d.isprintable()
    # a docstring made of it is one string literal whose value is that text
    tree = ast.parse(f'"""{d}"""')
    assert len(tree.body) == 1 and tree.body[0].value.value == d
    s = system_name(text)
    assert s and all(ch.isascii() and (ch.isalnum() or ch == "_") for ch in s)


@pytest.mark.parametrize("bad", ["", "1abc", "_reserved", "a-b", "a.b", "int", "é", "a b",
                                 "x" * 32, 5, None])
def test_identifier_refuses(bad):
    with pytest.raises(ParameterError, match="basename"):
        identifier(bad, "export basename")


def test_export_basename_validated(model, design, tmp_path):
    with pytest.raises(ParameterError, match="export basename"):
        ex.export(model, design, "c", tmp_path, basename="x */ evil")
    assert not any(tmp_path.iterdir())  # refused before writing anything


# --------------------------------------------------------------------------- model text


@pytest.mark.parametrize("key", REFUSED_NAMES)
def test_refused_names(key, tmp_path, capsys):
    path = write_model(tmp_path, meta__name=REFUSED_NAMES[key])
    code, out, err = run_cli(["info", path], capsys)
    assert_one_line_error(code, err, str(path), "meta.name")
    assert len(err) < 500  # a 10 kB name is not echoed back whole


@pytest.mark.parametrize("key", HOSTILE_NAMES)
def test_hostile_name_loads_exactly(key, tmp_path):
    name = HOSTILE_NAMES[key]
    m = load_model(write_model(tmp_path, meta__name=name, meta__source=name + " (source)"))
    assert m.name == name and m.source == name + " (source)"


#: Every text the export must survive, including those the loader refuses (an API user can
#: build a Model without the loader).
EXPORT_NAMES = {**HOSTILE_NAMES, **REFUSED_NAMES,
                "py_docstring_injection_newlines":
                    'x"""\nimport sys; sys.stderr.write("INJECTED\\n")\n"""'}


def _hostile(model, key):
    name = EXPORT_NAMES[key]
    return dataclasses.replace(model, name=name, source=f"{name} | source: {name}")


@pytest.mark.skipif(GCC is None, reason="no C compiler")
@pytest.mark.parametrize("key", EXPORT_NAMES)
def test_c_export_of_hostile_name_compiles(key, model, design, functions, tmp_path):
    hm = _hostile(model, key)
    c_text, h_text = ex.c_source(functions, hm, design)
    (tmp_path / "eha_controller.c").write_text(c_text)
    (tmp_path / "eha_controller.h").write_text(h_text)
    r = subprocess.run([GCC, "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-c",
                        "eha_controller.c", "-o", "o.o"], cwd=tmp_path, capture_output=True,
                       text=True)
    assert r.returncode == 0, r.stderr
    # the model's text only ever appears inside the one header comment of each file
    for text in (c_text, h_text):
        head, _, rest = text.partition("*/")
        assert "Model:" in head and "Model:" not in rest


@pytest.mark.skipif(GCC is None, reason="no C compiler")
def test_header_refuses_fast_math(model, design, functions, tmp_path):
    c_text, h_text = ex.c_source(functions, model, design)
    (tmp_path / "eha_controller.c").write_text(c_text)
    (tmp_path / "eha_controller.h").write_text(h_text)
    r = subprocess.run([GCC, "-std=c99", "-O2", "-ffast-math", "-c", "eha_controller.c"],
                       cwd=tmp_path, capture_output=True, text=True)
    assert r.returncode != 0 and "fast-math" in r.stderr
    # -ffinite-math-only alone also removes isfinite(): refused too
    r = subprocess.run([GCC, "-std=c99", "-O2", "-ffinite-math-only", "-c",
                        "eha_controller.c"], cwd=tmp_path, capture_output=True, text=True)
    assert r.returncode != 0 and "fast-math" in r.stderr


_ALLOWED_TOP = (ast.Import, ast.Assign, ast.FunctionDef)


@pytest.mark.parametrize("key", EXPORT_NAMES)
def test_python_export_of_hostile_name_only_computes(key, model, design, functions, tmp_path,
                                                     capfd):
    hm = _hostile(model, key)
    text = ex.python_source(functions, hm, design)
    tree = ast.parse(text)
    # module = docstring, `import math`, constant assignments, function definitions
    assert isinstance(tree.body[0], ast.Expr) and isinstance(tree.body[0].value, ast.Constant)
    for node in tree.body[1:]:
        assert isinstance(node, _ALLOWED_TOP), ast.dump(node)[:200]
        if isinstance(node, ast.Import):
            assert [a.name for a in node.names] == ["math"]
        if isinstance(node, ast.Assign):
            ast.literal_eval(node.value)  # a literal (number or string), nothing evaluated
    path = tmp_path / "eha_controller.py"
    path.write_text(text)
    spec = importlib.util.spec_from_file_location(f"hostile_{key}", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    cap = capfd.readouterr()
    assert cap.out == "" and cap.err == ""  # importing printed nothing (no injected code ran)
    assert mod.MODEL_NAME == hm.name and mod.MODEL_SOURCE == hm.source  # exact text kept
    x = [0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -3529.0]
    # same function, same floats: the exported module equals the in-process callable exactly
    assert mod.eha_dvsmc_law(x) == functions[0].python(x)


def test_manifest_keeps_the_exact_text(model, design, tmp_path):
    hm = _hostile(model, "py_docstring_injection")
    paths = ex.export(hm, design, "python", tmp_path, n_vectors=1)
    man = json.loads(paths["manifest"].read_text())
    assert man["model"]["name"] == hm.name and man["model"]["source"] == hm.source


def test_cli_export_injection_end_to_end(tmp_path, design_file):
    """The reported exploit, through the real command: refused with newlines (no control
    characters in a name); without them exported, and nothing runs on import."""
    path = write_model(tmp_path, meta__name=EXPORT_NAMES["py_docstring_injection_newlines"])
    r = subprocess.run([sys.executable, "-m", "eha_design", "export", str(path), "--lang",
                        "python", "--out", str(tmp_path / "o1"), "--design", str(design_file)],
                       capture_output=True, text=True, cwd=REPO)
    assert_one_line_error(r.returncode, r.stderr, str(path), "meta.name")
    name = HOSTILE_NAMES["py_docstring_injection"]
    path = write_model(tmp_path, meta__name=name)
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "eha_design", "export", str(path), "--lang",
                        "python", "--out", str(out), "--design", str(design_file),
                        "--vectors", "1"], capture_output=True, text=True, cwd=REPO)
    assert r.returncode == 0, r.stderr
    r = subprocess.run([sys.executable, "-E", "-s", "-c", "import eha_controller as m; "
                        "print(len(m.MODEL_NAME))"], capture_output=True, text=True, cwd=out)
    assert r.returncode == 0 and "INJECTED" not in r.stderr + r.stdout, r.stderr
    assert r.stdout.strip() == str(len(name))


# --------------------------------------------------------------------------- wrong types, files

#: (changes to the default model, text every error line must contain)
WRONG = {
    "sources_string": ({"motor__sources": "Table 1"}, "motor.sources"),
    "sources_list": ({"pump__sources": [1, 2]}, "pump.sources"),
    "source_value_number": ({"motor__sources": {"resistance": 5}}, "motor.sources.resistance"),
    "source_for_unknown_key": ({"motor__sources": {"resistanse": "x"}}, "resistanse"),
    "design_number": ({"design": 5}, "design"),
    "design_block_string": ({"design": {"dvsmc": "fast"}}, "design.dvsmc"),
    "name_number": ({"meta__name": 5}, "meta.name"),
    "source_number": ({"meta__source": 1.5}, "meta.source"),
    "meta_string": ({"meta": "wang"}, "meta"),
    "value_string": ({"motor__resistance": "0.2"}, "motor.resistance"),
    "value_bool": ({"motor__resistance": True}, "motor.resistance"),
    "value_list": ({"motor__resistance": [0.2]}, "motor.resistance"),
    "value_table": ({"motor__resistance": {"x": 1}}, "motor.resistance"),
    "section_number": ({"motor": 5}, "motor"),
    "missing_section": ({"pump": None}, "pump"),
    "tiny": ({"motor__resistance": 1e-300}, "motor.resistance"),
    "huge": ({"cylinder__bulk_modulus": 1e300}, "cylinder.bulk_modulus"),
    "huge_bus": ({"motor__bus_voltage": 1e300}, "motor.bus_voltage"),
    "huge_stroke": ({"cylinder__stroke": 1e300}, "cylinder.stroke"),
    "negative": ({"load__mass": -1.0}, "load.mass"),
    "unknown_key_long": ({"motor__" + "k" * 5000: 1.0}, "unknown key motor."),
}


@pytest.mark.parametrize("case", WRONG)
def test_wrong_types_one_line(case, tmp_path, capsys):
    changes, needle = WRONG[case]
    path = write_model(tmp_path, **changes)
    for command in (["info"], ["derive"], ["check"]):
        code, out, err = run_cli([*command, path], capsys)
        assert_one_line_error(code, err, str(path), needle)
        assert len(err) < 600


def _bad_files(tmp_path):
    """File-level failures: (path, text the error must contain)."""
    latin1 = tmp_path / "latin1.toml"
    latin1.write_bytes(dump_toml({**BASE, "meta": {"name": "x"}}).encode() + b"\n# \xe9\xff\n")
    binary = tmp_path / "binary.toml"
    binary.write_bytes(bytes(range(256)) * 4)
    folder = tmp_path / "folder.toml"
    folder.mkdir()
    empty = tmp_path / "empty.toml"
    empty.write_text("")
    bad_toml = tmp_path / "bad.toml"
    bad_toml.write_text("[meta\nname = 'x'")
    cases = [(latin1, "not UTF-8"), (binary, "not UTF-8"), (folder, "directory"),
             (empty, "meta.name"), (bad_toml, "malformed TOML"),
             (tmp_path / "missing.toml", "not found")]
    if os.geteuid() != 0:  # root reads a mode-000 file anyway
        locked = tmp_path / "locked.toml"
        locked.write_text(dump_toml(BASE))
        locked.chmod(0)
        cases.append((locked, "cannot read"))
    return cases


def test_bad_model_and_design_files(tmp_path, capsys):
    for path, needle in _bad_files(tmp_path):
        code, out, err = run_cli(["info", path], capsys)
        assert_one_line_error(code, err, needle)
        code, out, err = run_cli(["check", "wang2021", "--design", path], capsys)
        assert_one_line_error(code, err, str(path))  # the design file is named


def test_unreadable_file_as_root_via_proc(tmp_path, capsys):
    """Reading /proc/self/mem at offset 0 fails with EIO for anyone (root included)."""
    code, out, err = run_cli(["info", "/proc/self/mem"], capsys)
    assert_one_line_error(code, err, "/proc/self/mem")


def test_design_file_wrong_types(tmp_path, capsys):
    for text, needle in (("design = 5", "design must be a table"),
                         ("[design]\ndvsmc = 'fast'", "design.dvsmc"),
                         ("[design.dvsmc]\nomega_n = 'x'", "design.dvsmc.omega_n"),
                         ("[other]\nx = 1", "no [design] section")):
        path = tmp_path / "d.toml"
        path.write_text(text)
        code, out, err = run_cli(["check", "wang2021", "--design", path, "--json"], capsys)
        assert_one_line_error(code, err, str(path), needle)


def test_partial_design_block_completed_from_default(tmp_path, capsys, design):
    """A partial [design.dvsmc] in a --design file is completed from the default design, as
    inside a model file."""
    path = tmp_path / "partial.toml"
    path.write_text("[design.dvsmc]\nomega_n = 17.5\n")
    got = design_for(load_model("wang2021"), path)
    assert got.dvsmc.omega_n == 17.5
    assert got.dvsmc.xi_max == design.dvsmc.xi_max and got.observer == design.observer
    model_file = write_model(tmp_path, file="with_design.toml",
                             design={"dvsmc": {"omega_n": 17.5}})
    assert design_for(load_model(model_file)) == got


@pytest.mark.parametrize("command", ["info", "derive", "check", "export", "simulate",
                                     "tune-pid", "optimise"])
def test_every_command_one_line_for_bad_model(command, tmp_path):
    """Through the real interpreter: exit 2, one stderr line, no traceback, for every command."""
    path = write_model(tmp_path, meta__name="v1.2", motor__sources="oops")
    extra = {"export": ["--lang", "c", "--out", str(tmp_path / "o")]}.get(command, [])
    r = subprocess.run([sys.executable, "-m", "eha_design", command, str(path), *extra],
                       capture_output=True, text=True, cwd=REPO, timeout=120)
    assert_one_line_error(r.returncode, r.stderr, str(path), "motor.sources")


def test_reproduce_one_line_for_bad_model(tmp_path):
    path = tmp_path / "x.toml"
    path.write_bytes(b"\xff\xfe")
    r = subprocess.run([sys.executable, "-m", "eha_design", "reproduce", "--model", str(path),
                        "--out", str(tmp_path / "o")], capture_output=True, text=True,
                       cwd=REPO, timeout=120)
    assert_one_line_error(r.returncode, r.stderr, str(path), "UTF-8")


# --------------------------------------------------------------------------- extreme values


@pytest.mark.parametrize("value", [1e-18, 1e18])
def test_extreme_accepted_values_never_print_nan(value, model):
    """At the edges of params.MAGNITUDE_RANGE every parameter either gives finite derived
    coefficients (strict JSON: no NaN/Infinity) or a one-line error, never -inf/nan."""
    from eha_design.cli.derive import derive_dict
    from eha_design.errors import EhaDesignError
    from eha_design.params import parameter_keys

    for key in parameter_keys():
        try:
            m = model.with_values({key: value})
            data = derive_dict(m)
        except EhaDesignError:
            continue
        json.dumps({k: data[k] for k in ("g3", "A1", "A2", "A3", "fd")}, allow_nan=False)


def test_derive_beyond_range_one_line(tmp_path, capsys):
    for key, v in (("cylinder__bulk_modulus", 1e300), ("motor__inertia", 1e-300)):
        path = write_model(tmp_path, **{key: v})
        code, out, err = run_cli(["derive", path], capsys)
        assert_one_line_error(code, err, key.replace("__", "."), "1e-18")
        assert out == ""


@pytest.mark.parametrize("key,value", [("motor.bus_voltage", 1e12), ("cylinder.stroke", 1e15),
                                       ("motor.bus_voltage", 1.0), ("ratings.pressure", 11.0)])
def test_absurd_values_get_plausibility_warnings(key, value, model):
    from eha_design.derived import plausibility

    found = [f for f in plausibility(model.with_values({key: value}))
             if f.code == "outside_typical_range"]
    assert found and key in found[0].message and found[0].severity == "warning"


def test_shipped_models_within_typical_ranges():
    from eha_design.derived import plausibility

    for name in ("wang2021", "compact_eha", "wang2021_as_printed"):
        assert not [f for f in plausibility(load_model(name))
                    if f.code == "outside_typical_range"], name


@pytest.mark.parametrize("key", EXPORT_NAMES)
def test_system_names_from_any_model_name(key, model):
    """python-control rejects '.' in system names: every name gives a valid linearisation."""
    from eha_design.model.plant import linearize

    sys_ = linearize(_hostile(model, key))
    assert sys_.name.startswith("eha_") and "." not in sys_.name
    assert sys_.nstates == 5


def test_info_of_a_dotted_name_through_the_cli(tmp_path, capsys):
    path = write_model(tmp_path, meta__name="Li et al. 2018 EHA v1.2")
    code, out, err = run_cli(["info", path], capsys)
    assert code == 0 and "Li et al. 2018 EHA v1.2" in out, err


# --------------------------------------------------------------------------- the study's report


def _rendered_text(html_text: str) -> str:
    import html as html_mod

    return html_mod.unescape(re.sub(r"<[^>]+>", "", html_text))


@pytest.mark.parametrize("key", HOSTILE_NAMES)
def test_report_shows_model_text_as_written(key, model):
    """A hostile name or source in the study's report (report.md and report.html): shown as
    written, never markup, a link, HTML or math. Independent truth for the Markdown: a
    CommonMark renderer (markdown-it-py, a dependency of jupytext in the test extras)."""
    markdown_it = pytest.importorskip("markdown_it")
    from eha_design.sanitize import markdown_text, one_line
    from eha_design.study.report import Report
    from eha_design.study.reproduction import model_phrase

    name = HOSTILE_NAMES[key]
    hm = dataclasses.replace(model, name=name, source=name)
    doc = Report("T").paragraph(f"Model: {model_phrase(hm)}. Source: "
                                f"{markdown_text(hm.source)}.")
    shown = one_line(name)  # as every terminal line: control and bidi characters as \\uXXXX
    expected = f"Model: the model '{shown}'. Source: {shown}."
    md_html = markdown_it.MarkdownIt("commonmark").render(doc.markdown())
    ours = doc.html()
    for page in (md_html, ours):
        body = page[page.index("<p>"):page.rindex("</p>") + 4]
        assert _rendered_text(body) == expected, body
        assert re.findall(r"<(\w+)", body) == ["p"], body  # no tag but the paragraph's


@pytest.mark.parametrize("body, needle", [
    ("parameters = 5", "sweep.parameters must be a table"),
    ("grid = 5", "sweep.grid must be a table"),
    ('scenarios = "step:0.1"', "sweep.scenarios must be a list"),
    ('specs = "overshoot_pct<=1"', "sweep.specs must be a list"),
    ('parameters = {"load.mass" = 5}', "load.mass"),
    ("runs = -3", "runs"),
    ("seed = 1.5", "seed"),
])
def test_sweep_file_wrong_types_one_line(body, needle, tmp_path, capsys):
    path = tmp_path / "sweep.toml"
    path.write_text(f"[sweep]\n{body}\n")
    code, _, err = run_cli(["sweep", "--config", path, "--no-progress"], capsys)
    assert_one_line_error(code, err, needle)

"""The compile-and-cache step (eha_design.codegen.compile): damaged, swapped or unusable cache
entries are never loaded; they are rebuilt, or the code is compiled elsewhere with a warning.

Each test compiles a one-function C library (milliseconds) into its own cache under
``tmp_path``; the truth is what the loaded library returns (the value its source encodes).
"""

import ctypes
import os
import shutil

import pytest

from eha_design.codegen import compile as cc
from eha_design.errors import SimulationError

pytestmark = pytest.mark.skipif(not cc.compiler_available(), reason="needs a C compiler")

FLAGS = ("-O0", "-fPIC", "-shared")


def _job(value: int, name: str = "probe") -> cc.Job:
    return cc.Job(name, f"int eha_probe(void) {{ return {value}; }}\n", FLAGS)


def _value(path) -> int:
    return ctypes.CDLL(str(path)).eha_probe()


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv(cc.CACHE_ENV, str(tmp_path / "cache"))
    monkeypatch.setattr(cc, "_FALLBACK", {})
    return tmp_path / "cache"


def test_a_library_is_compiled_once_and_verified(cache):
    (path,) = cc.libraries("t", [_job(41)])
    assert path.parent == cache / "t" and _value(path) == 41
    assert cc.verified(path, cc.library_key(_job(41)))
    stamp = path.stat().st_mtime_ns
    assert cc.libraries("t", [_job(41)]) == [path] and path.stat().st_mtime_ns == stamp
    # No stray files: the library, its record, nothing half-written.
    assert sorted(p.name for p in path.parent.iterdir()) == [path.name, path.name + ".sha256"]


@pytest.mark.parametrize("damage", ["truncated", "zeroed", "garbage", "empty", "no record"])
def test_a_damaged_library_is_rebuilt_not_loaded(cache, damage):
    (path,) = cc.libraries("t", [_job(42, f"probe_{damage.replace(' ', '_')}")])
    data = path.read_bytes()
    if damage == "truncated":  # 0.1.0: a bus error on loading
        path.write_bytes(data[: len(data) // 2])
    elif damage == "zeroed":  # 0.1.0: a segmentation fault
        path.write_bytes(bytes(len(data)))
    elif damage == "garbage":
        path.write_bytes(os.urandom(len(data)))
    elif damage == "empty":
        path.write_bytes(b"")
    else:
        path.with_name(path.name + ".sha256").unlink()
    job = _job(42, f"probe_{damage.replace(' ', '_')}")
    assert not cc.verified(path, cc.library_key(job))
    (again,) = cc.libraries("t", [job])
    assert again == path and _value(again) == 42


@pytest.mark.parametrize("with_record", [False, True])
def test_another_library_copied_over_is_rebuilt(cache, with_record):
    # 0.1.0: the SMC library copied over the DV-SMC one ran and gave wrong results.
    one, two = cc.libraries("t", [_job(1, "one"), _job(2, "two")])
    shutil.copyfile(one, two)
    if with_record:  # the record too: its key is the other library's
        shutil.copyfile(one.with_name(one.name + ".sha256"), two.with_name(two.name + ".sha256"))
    (again,) = cc.libraries("t", [_job(2, "two")])
    assert again == two and _value(again) == 2


def test_a_file_where_the_cache_folder_should_be_falls_back_with_a_warning(cache):
    cache.mkdir()
    (cache / "t").write_text("not a folder")
    with pytest.warns(cc.CacheWarning, match=r"is not usable .*EHA_DESIGN_CACHE"):
        (path,) = cc.libraries("t", [_job(7)])
    assert _value(path) == 7 and (cache / "t").read_text() == "not a folder"
    # One warning per process and folder: the fallback is reused, and is verified like a cache.
    assert cc.libraries("t", [_job(7)]) == [path]


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0,
                    reason="root writes into read-only folders")
def test_a_read_only_cache_falls_back_with_a_warning(cache):
    (cache / "t").mkdir(parents=True)
    (cache / "t").chmod(0o555)
    try:
        with pytest.warns(cc.CacheWarning, match="is not usable"):
            (path,) = cc.libraries("t", [_job(8)])
        assert _value(path) == 8 and not any((cache / "t").iterdir())
    finally:
        (cache / "t").chmod(0o755)


def test_a_folder_where_the_library_should_be_falls_back(cache):
    job = _job(9)
    target = cache / "t" / f"probe_{cc.library_key(job)}.so"
    target.mkdir(parents=True)
    with pytest.warns(cc.CacheWarning):
        (path,) = cc.libraries("t", [job])
    assert path != target and _value(path) == 9


def test_a_verified_library_is_used_without_a_compiler(cache, monkeypatch):
    (path,) = cc.libraries("t", [_job(5)])
    key = cc.library_key(_job(5))
    monkeypatch.setattr(cc, "compiler", lambda: None)
    # The key names the compiler, so look the library up under the key it was built with.
    monkeypatch.setattr(cc, "library_key", lambda job, c=None: key)
    assert cc.libraries("t", [_job(5)]) == [path]
    path.write_bytes(b"")
    with pytest.raises(SimulationError, match="needs a C compiler"):
        cc.libraries("t", [_job(5)])


def test_a_compile_error_is_reported_and_leaves_no_library(cache):
    bad = cc.Job("bad", "int eha_probe(void) { return }\n", FLAGS)
    with pytest.raises(SimulationError, match="compiling the probe failed: .*error"):
        cc.libraries("t", [bad], what="the probe")
    assert not list((cache / "t").glob("*.so"))


def test_the_inlined_fmin_fmax_of_the_simulation_library_are_libms_bit_for_bit(cache):
    """The C backend replaces CasADi's calls of libm's fmin / fmax by comparisons
    (engine.inline_minmax) and compiles with its own flags; the truth is libm itself, on every
    pair of special doubles (signed zeros, NaNs of both signs, infinities, subnormals)."""
    import ctypes.util
    import itertools
    import math
    import struct

    import casadi as ca

    from eha_design.sim import engine

    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    f = ca.Function("eha_mm", [x, y], [ca.vertcat(ca.fmin(x, y), ca.fmax(x, y))])
    cg = ca.CodeGenerator("eha_mm.c", {"with_header": False})
    cg.add(f)
    plain = cg.dump()
    source = engine.inline_minmax(plain)
    assert source != plain and "return fmin(" not in source and "return fmax(" not in source
    (path,) = cc.libraries("t", [cc.Job("eha_mm", source, engine.CFLAGS)])
    lib = ctypes.CDLL(str(path))
    libm = ctypes.CDLL(ctypes.util.find_library("m"))
    for fn in (libm.fmin, libm.fmax):
        fn.restype, fn.argtypes = ctypes.c_double, [ctypes.c_double, ctypes.c_double]
    dbl = ctypes.c_double
    values = [0.0, -0.0, 1.0, -1.0, 5e-324, -5e-324, math.inf, -math.inf, math.nan,
              -math.nan, 1e308]
    bits = struct.Struct("<d").pack
    for a, b in itertools.product(values, repeat=2):
        xa, xb, out = dbl(a), dbl(b), (dbl * 2)()
        arg = (ctypes.c_void_p * 2)(ctypes.addressof(xa), ctypes.addressof(xb))
        res = (ctypes.c_void_p * 1)(ctypes.addressof(out))
        assert lib.eha_mm(arg, res, None, None, 0) == 0
        assert bits(out[0]) == bits(libm.fmin(a, b)), (a, b)
        assert bits(out[1]) == bits(libm.fmax(a, b)), (a, b)

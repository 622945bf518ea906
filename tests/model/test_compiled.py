"""The compiled evaluation path: same numbers as CasADi's VM, built once per machine, VM fallback."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from capaman_opt import Cubic, Model, Payload
from capaman_opt.bench.model import random_states
from capaman_opt.model import compiled


def test_compiled_agrees_with_the_virtual_machine() -> None:
    if not compiled.enabled():  # the test machine has a compiler: a missing one is a failure here
        raise AssertionError("no C compiler: the default path cannot be tested")
    a, ad, add = random_states(2000, seed=3)
    for payload in (None, Payload(1.5, (0.01, -0.02, 0.03))):
        fast, vm = Model(payload=payload), Model(payload=payload, compiled=False)
        assert fast.compiled and not vm.compiled
        np.testing.assert_allclose(fast.torques(a, ad, add), vm.torques(a, ad, add), rtol=0, atol=1e-12)
        law = Cubic(np.radians([[60] * 3, [120] * 3]), [0.0, 0.5])
        tr = law.sample(np.linspace(0, 0.5, 50_001))  # long enough for the threaded map
        e1, e2 = fast.evaluate(tr), vm.evaluate(tr)
        for name in ("tau", "tau_P", "tau_M", "pose", "pose_ddot", "s", "F", "margin", "cond"):
            np.testing.assert_allclose(getattr(e1, name), getattr(e2, name), rtol=1e-12, atol=1e-12)


def _run(code: str, env: dict) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)


# A process's first lines: the model's torques evaluated once (``m``, ``tau`` and ``compiled`` defined).
_EVAL = (
    "import numpy as np; from capaman_opt import Model; from capaman_opt.model import compiled; m = Model(); "
    "tau = m.torques(np.full((4, 3), 1.2), np.zeros((4, 3)), np.zeros((4, 3)))[0, 0]; "
)


def test_a_second_process_loads_the_library_without_compiling(tmp_path: Path) -> None:
    env = {**os.environ, "CAPAMAN_OPT_CACHE": str(tmp_path)}
    code = _EVAL + "print(tau); print(compiled.built_count())"
    first = _run(code, env)
    assert first.returncode == 0, first.stderr
    assert first.stdout.split()[-1] == "1"  # this process compiled the torque library
    libs = sorted(tmp_path.glob("*.so"))
    assert [p.name.split("_")[0] for p in libs] == ["tau"]
    stamp = libs[0].stat().st_mtime_ns
    second = _run(code, env)
    assert second.returncode == 0 and second.stdout.split()[0] == first.stdout.split()[0]
    assert second.stdout.split()[-1] == "0"  # loaded, not compiled
    assert sorted(tmp_path.glob("*.so")) == libs and libs[0].stat().st_mtime_ns == stamp
    assert not list(tmp_path.glob("tmp*"))  # no half-written library left behind


def test_without_a_compiler_the_vm_is_used_and_said_once(tmp_path: Path) -> None:
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    env = {**os.environ, "PATH": str(bin_dir), "CAPAMAN_OPT_CACHE": str(tmp_path / "cache")}
    code = (
        "import numpy as np; from capaman_opt import Model; m = Model(); print(m.compiled); "
        "z = np.zeros((3, 3)); m.torques(z + 1.2, z, z); Model().torques(z + 1.2, z, z)"
    )
    res = _run(code, env)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "False"
    assert res.stderr.count("no C compiler") == 1  # two models, one warning
    assert not (tmp_path / "cache").exists()


def test_jit_off_by_environment(tmp_path: Path) -> None:
    env = {**os.environ, "CAPAMAN_OPT_JIT": "0", "CAPAMAN_OPT_CACHE": str(tmp_path)}
    res = _run("from capaman_opt import Model; print(Model().compiled)", env)
    assert res.stdout.strip() == "False" and not list(tmp_path.iterdir())


def test_a_background_build_is_seen_until_its_library_appears(tmp_path: Path, monkeypatch) -> None:
    import casadi as ca

    monkeypatch.setenv("CAPAMAN_OPT_CACHE", str(tmp_path))
    x = ca.SX.sym("x", 2)
    fun = ca.Function("bg_probe", [x], [ca.sin(x) * x[0]])
    assert compiled.building() == []
    assert compiled.compile_later(fun, "-O1")
    assert [p.name for p in compiled.building()] == [f".building-{compiled.library_path(fun, '-O1').name}"]
    assert not compiled.compile_later(fun, "-O1")  # one build per library at a time
    assert compiled.wait_for_builds(120.0) < 120.0
    assert compiled.building() == []
    lib = compiled.cached(fun, "-O1")
    assert lib is not None
    np.testing.assert_allclose(lib(ca.DM([0.5, 1.0])).full().ravel(), np.sin([0.5, 1.0]) * 0.5, rtol=1e-15)


def test_an_abandoned_build_marker_is_not_a_build_under_way(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setenv("CAPAMAN_OPT_CACHE", str(tmp_path))
    old, new = tmp_path / ".building-old.so", tmp_path / ".building-new.so"
    old.mkdir()
    new.mkdir()
    two_hours_ago = old.stat().st_mtime - 7200
    os.utime(old, (two_hours_ago, two_hours_ago))
    assert compiled.building() == [new]
    new.rmdir()
    assert compiled.wait_for_builds(5.0) < 1.0  # the abandoned one is not waited for


def test_with_the_cache_off_the_model_is_compiled_into_a_folder_removed_at_exit(tmp_path: Path) -> None:
    home, tmp = tmp_path / "home", tmp_path / "tmp"
    tmp.mkdir()
    env = {**os.environ, "CAPAMAN_OPT_CACHE": "off", "HOME": str(home), "TMPDIR": str(tmp)}
    env.pop("XDG_CACHE_HOME", None)
    code = _EVAL + (
        "print(m.compiled, tau); "
        "print(compiled.built_count(), compiled.cache_dir(), len(list(compiled.cache_dir().glob('*.so'))))"
    )
    res = _run(code, env)
    assert res.returncode == 0, res.stderr
    (on, tau), (built, folder, libs) = (line.split() for line in res.stdout.splitlines())
    assert on == "True" and np.isfinite(float(tau))
    assert int(built) >= 1 and int(libs) >= 1 and Path(folder).parent == tmp  # compiled into a private folder
    assert not list(tmp.iterdir()) and not home.exists()  # removed at exit; nothing in the user's cache


def test_with_the_cache_off_nothing_is_built_in_the_background(monkeypatch) -> None:
    import casadi as ca

    monkeypatch.setenv("CAPAMAN_OPT_CACHE", "off")
    x = ca.SX.sym("x", 2)
    fun = ca.Function("bg_probe_off", [x], [ca.cos(x) * x[1]])
    assert not compiled.compile_later(fun, "-O1")
    assert compiled.building() == []

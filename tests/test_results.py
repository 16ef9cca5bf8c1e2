import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from thesislib import results as R
from thesislib.results import NonFiniteError, RunStore, cached_run, run_key
from fixtures.toy import ToyConfig, counting_run, square_run


def test_cache_hit_and_miss(tmp_path):
    store = RunStore(tmp_path)
    calls = []

    def fn(cfg, ctx):
        calls.append(cfg)
        return square_run(cfg)

    assert store.run(fn, ToyConfig(x=3), name="sq")["y"] == 9
    assert store.run(fn, ToyConfig(x=3), name="sq")["y"] == 9
    assert len(calls) == 1, "same config must be served from the cache"
    assert store.run(fn, ToyConfig(x=4), name="sq")["y"] == 16
    assert len(calls) == 2, "a changed config must be recomputed"
    store.run(fn, ToyConfig(x=3), name="sq", force=True)
    assert len(calls) == 3, "force=True recomputes"


def test_key_depends_on_name_config_code_and_version(monkeypatch):
    k = run_key("a", ToyConfig(), code="c1")
    assert k == run_key("a", ToyConfig(), code="c1")
    assert k != run_key("b", ToyConfig(), code="c1")
    assert k != run_key("a", ToyConfig(seed=1), code="c1")
    assert k != run_key("a", ToyConfig(), code="c2")
    monkeypatch.setattr(R, "__version__", "9.9.9")
    assert k != run_key("a", ToyConfig(), code="c1")
    with pytest.raises(TypeError, match="fingerprint string"):
        run_key("a", ToyConfig(), code=square_run)


RUN_MODULE = """
OFFSET = {offset}
def run(cfg, ctx):
    return {{"y": cfg.x + OFFSET}}
"""


def _write_module(folder, name, text):
    path = folder / f"{name}.py"
    path.write_text(text)
    # a new mtime and size even within one clock tick: the edit must be seen
    os.utime(path, ns=(time.time_ns(), time.time_ns() + len(text)))
    return path


def _fresh_import(folder, name, monkeypatch):
    import importlib

    monkeypatch.syspath_prepend(str(folder))
    sys.modules.pop(name, None)
    importlib.invalidate_caches()
    return importlib.import_module(name)


def test_editing_a_run_function_changes_its_key_and_recomputes(tmp_path, monkeypatch):
    """The cache follows the code: after an edit of the run's module, the stored result of
    the old code is not returned."""
    src = tmp_path / "src"
    src.mkdir()
    _write_module(src, "tl_edited_run", RUN_MODULE.format(offset=0))
    mod = _fresh_import(src, "tl_edited_run", monkeypatch)
    store = RunStore(tmp_path / "res")
    old_key = store.run_dir(mod.run, ToyConfig(x=2)).name
    assert store.run(mod.run, ToyConfig(x=2))["y"] == 2
    assert store.run(mod.run, ToyConfig(x=2))["y"] == 2, "unchanged code: served from the cache"

    _write_module(src, "tl_edited_run", RUN_MODULE.format(offset=100))
    mod = _fresh_import(src, "tl_edited_run", monkeypatch)
    assert store.run_dir(mod.run, ToyConfig(x=2)).name != old_key
    assert store.load(mod.run, ToyConfig(x=2)) is None, "the old code's result must not be found"
    assert store.run(mod.run, ToyConfig(x=2))["y"] == 102, "the edited code is what runs"
    # both results stay on disk, each recorded with its code fingerprint
    records = [json.loads(p.read_text()) for p in (tmp_path / "res").glob("*/*/result.json")]
    assert sorted(r["result"]["y"] for r in records) == [2, 102]
    assert len({r["code"] for r in records}) == 2


def test_fingerprint_follows_imported_package_modules_and_declared_deps(tmp_path, monkeypatch):
    pkg = tmp_path / "tl_fp_pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    _write_module(pkg, "helper", "def f(x):\n    return x\n")
    _write_module(pkg, "other", "K = 1\n")
    _write_module(pkg, "runs", "def run(cfg, ctx):\n    from .helper import f\n    return {'y': f(cfg.x)}\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    for name in [m for m in sys.modules if m.startswith("tl_fp_pkg")]:
        sys.modules.pop(name)
    import importlib

    importlib.invalidate_caches()
    runs = importlib.import_module("tl_fp_pkg.runs")
    assert list(R.code_modules(runs.run)) == ["tl_fp_pkg.helper", "tl_fp_pkg.runs"], \
        "an import inside the function counts; an unrelated module does not"
    before = R.code_fingerprint(runs.run)
    _write_module(pkg, "helper", "def f(x):\n    return 2 * x\n")
    assert R.code_fingerprint(runs.run) != before, "editing an imported module changes the key"
    declared = R.depends_on("tl_fp_pkg.other")(runs.run)
    with_other = R.code_fingerprint(declared)
    assert "tl_fp_pkg.other" in R.code_modules(declared)
    _write_module(pkg, "other", "K = 2\n")
    assert R.code_fingerprint(declared) != with_other, "a declared module counts"
    with pytest.raises(ModuleNotFoundError, match="no_such_module"):
        R.code_fingerprint(R.depends_on("tl_fp_pkg.no_such_module")(lambda c, x: {}))


def test_fingerprint_of_the_package_runs_leaves_out_the_cache_machinery():
    from thesislib.background.offline import run_continuum

    mods = R.code_modules(run_continuum)
    assert "thesislib.background.offline" in mods and "thesislib.nets" in mods
    assert not set(mods) & (R.CODE_NEUTRAL_MODULES - {"thesislib.background.offline"})


def test_store_needs_the_run_function_not_a_name(tmp_path):
    with pytest.raises(TypeError, match="pass the run function"):
        RunStore(tmp_path).load("sq", ToyConfig())


def test_result_and_config_files(tmp_path):
    store = RunStore(tmp_path)
    cached_run(square_run, ToyConfig(x=2), store=store)
    d = store.run_dir(square_run, ToyConfig(x=2))
    record = json.loads((d / "result.json").read_text())
    assert record["result"]["y"] == 4 and record["version"]
    assert record["code"] == R.code_fingerprint(square_run)
    config = json.loads((d / "config.json").read_text())
    assert config["config"]["x"] == 2 and config["code"] == record["code"]
    assert "fixtures.toy" in config["code_modules"]
    assert not list(d.glob(".*.tmp")), "no temporary files left behind"


def test_written_files_get_normal_permissions(tmp_path):
    """mkstemp creates 0600 files; results and figures must be readable by others on a
    shared filesystem (0666 less the umask)."""
    old = os.umask(0o022)
    try:
        cached_run(square_run, ToyConfig(x=2), store=tmp_path)
        R.atomic_write_bytes(tmp_path / "fig" / "a.tex", b"x")
        os.umask(0o027)
        R.atomic_write_bytes(tmp_path / "fig" / "b.tex", b"x")
    finally:
        os.umask(old)
    d = RunStore(tmp_path).run_dir(square_run, ToyConfig(x=2))
    for f in (d / "result.json", d / "config.json", tmp_path / "fig" / "a.tex"):
        assert f.stat().st_mode & 0o777 == 0o644, (f, oct(f.stat().st_mode))
    assert (tmp_path / "fig" / "b.tex").stat().st_mode & 0o777 == 0o640, "the umask is respected"


def test_half_written_temp_file_is_not_a_result(tmp_path):
    store = RunStore(tmp_path)
    d = store.run_dir(square_run, ToyConfig(), name="sq")
    d.mkdir(parents=True)
    (d / ".result.json.abc.tmp").write_text('{"result": {"y": 12')  # a write cut short
    assert store.load(square_run, ToyConfig(), name="sq") is None
    assert store.run(square_run, ToyConfig(), name="sq")["y"] == 1


@pytest.mark.parametrize("content", [b"{not json", b'{"result": {"y": 1', b'{"result": "\xff\xfe caf\xe9"}',
                                     b"\x80\x81\x82", b'{"no result": 1}'])
def test_corrupt_result_is_moved_aside_not_lost_and_recomputed(tmp_path, content):
    """Not JSON, cut short, not UTF-8 (a bare UnicodeDecodeError before) or without a
    result: moved aside with a warning that names the file, then recomputed."""
    store = RunStore(tmp_path)
    d = store.run_dir(square_run, ToyConfig(x=3), name="sq")
    d.mkdir(parents=True)
    (d / "result.json").write_bytes(content)
    with pytest.warns(UserWarning, match=r"corrupt result .*result\.json moved to .*recomputed"):
        assert store.run(square_run, ToyConfig(x=3), name="sq")["y"] == 9
    kept = list(d.glob("result.json.corrupt-*"))
    assert len(kept) == 1 and kept[0].read_bytes() == content
    assert store.load(square_run, ToyConfig(x=3), name="sq")["y"] == 9


_FLAKY = {"fail": False}


def flaky_run(cfg, ctx):
    if _FLAKY["fail"]:
        raise RuntimeError("boom")
    return {"y": cfg.x ** 2}


def test_failed_run_stores_nothing_and_force_keeps_old_result(tmp_path, monkeypatch):
    store = RunStore(tmp_path)
    with pytest.raises(RuntimeError, match="on purpose"):
        store.run(square_run, ToyConfig(fail=True), name="sq")
    assert not store.has(square_run, ToyConfig(fail=True), name="sq")

    assert store.run(flaky_run, ToyConfig(x=5))["y"] == 25
    monkeypatch.setitem(_FLAKY, "fail", True)
    with pytest.raises(RuntimeError, match="boom"):
        store.run(flaky_run, ToyConfig(x=5), force=True)
    assert store.load(flaky_run, ToyConfig(x=5))["y"] == 25, "a failed forced re-run must not erase the result"


def test_nan_raises_clear_error_and_keeps_checkpoint(tmp_path):
    store = RunStore(tmp_path)
    cfg = ToyConfig(steps=6, nan_at=3)
    with pytest.raises(NonFiniteError, match=r"toy loss became nan at step 3 .*checkpoint is kept"):
        store.run(counting_run, cfg)
    assert not store.has(counting_run, cfg)
    assert (store.run_dir(counting_run, cfg) / "checkpoint.pt").exists()


def test_killed_run_resumes_from_checkpoint(tmp_path):
    """Kill a run with SIGKILL part-way, then ask for it again: it resumes."""
    steps, sleep = 40, 0.05
    cfg = ToyConfig(steps=steps, sleep=sleep)
    store = RunStore(tmp_path)
    ckpt = store.run_dir(counting_run, cfg) / "checkpoint.pt"
    proc = subprocess.Popen([sys.executable, "-m", "fixtures.toy", str(tmp_path), str(steps), str(sleep)])
    deadline = time.time() + 60
    while not ckpt.exists() and time.time() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert ckpt.exists() and not store.has(counting_run, cfg)
    res = store.run(counting_run, cfg)
    assert res["resumed_from"] > 0, "the second run must start from the checkpoint"
    assert res["visited"] == list(range(steps)), "every step done exactly once overall"
    assert res["total"] == steps * cfg.x
    assert not ckpt.exists(), "a finished run supersedes its checkpoint"


def test_result_must_be_a_dict(tmp_path):
    with pytest.raises(TypeError, match="must return a dict"):
        cached_run(lambda c, ctx: 3, ToyConfig(), store=tmp_path, name="bad")


def test_unstorable_config_is_rejected(tmp_path):
    with pytest.raises(TypeError, match="cannot store"):
        run_key("x", {"f": object()}, code="")


def test_checkpoint_holds_plain_state_and_loads_with_weights_only(tmp_path):
    """Checkpoints are read with torch.load(weights_only=True): numpy generators and
    arrays are stored as plain data, and come back as equal objects."""
    import numpy as np
    import torch

    ctx = R.RunContext(tmp_path, "run", "k")
    rng = np.random.default_rng(7)
    rng.random(3)
    net = torch.nn.Linear(2, 2)
    opt = torch.optim.Adam(net.parameters())
    net(torch.ones(1, 2)).sum().backward()
    opt.step()
    state = {"rng": rng, "legacy": np.random.RandomState(3), "arr": np.arange(6, dtype=np.float32).reshape(2, 3),
             "ints": np.array([1, 2], np.int64), "scalar": np.float64(0.5), "pair": (1, "a"),
             "infos": [{"t": np.ones(2), "r": 1.5}], "net": net.state_dict(), "opt": opt.state_dict(),
             "gen": torch.Generator().manual_seed(3).get_state()}
    ctx.checkpoint(state, 12)
    raw = torch.load(ctx.checkpoint_path, weights_only=True)  # raises if anything needs unpickling code
    assert raw["step"] == 12
    got, step = ctx.resume()
    assert step == 12
    expect = rng.random(4)
    assert np.array_equal(got["rng"].random(4), expect), "the generator continues where it was"
    assert got["legacy"].randint(1000) == np.random.RandomState(3).randint(1000)
    assert got["arr"].dtype == np.float32 and np.array_equal(got["arr"], state["arr"])
    assert got["ints"].dtype == np.int64 and got["arr"].flags.writeable
    assert got["scalar"] == 0.5 and got["pair"] == (1, "a")
    assert np.array_equal(got["infos"][0]["t"], np.ones(2)) and got["infos"][0]["r"] == 1.5
    net2 = torch.nn.Linear(2, 2)
    net2.load_state_dict(got["net"])
    assert torch.equal(net2.weight, net.weight)
    torch.optim.Adam(net2.parameters()).load_state_dict(got["opt"])
    assert torch.equal(got["gen"], state["gen"])


def test_checkpoint_refuses_objects_and_old_pickles_are_set_aside(tmp_path):
    import numpy as np
    import torch

    ctx = R.RunContext(tmp_path, "run", "k")
    with pytest.raises(TypeError, match=r"cannot checkpoint a .*ToyConfig.*state_dict"):
        ctx.checkpoint({"cfg": ToyConfig()}, 1)
    with pytest.raises(TypeError, match="Python objects"):
        ctx.checkpoint({"a": np.array([object()])}, 1)
    assert not ctx.checkpoint_path.exists()
    # a checkpoint that needs code to load (what older versions wrote) is never executed
    torch.save({"step": 3, "state": {"rng": np.random.default_rng(0)}}, ctx.checkpoint_path)
    with pytest.warns(UserWarning, match="unreadable checkpoint moved to"):
        assert ctx.resume() is None
    assert list(tmp_path.glob("checkpoint.corrupt-*")) and not ctx.checkpoint_path.exists()


def test_plain_state_keeps_empty_and_zero_dimensional_arrays():
    import io

    import torch

    from thesislib.results import from_plain_state, to_plain_state

    for a in (np.zeros((0, 3)), np.array(3.5), np.arange(4, dtype=np.int16)):
        buf = io.BytesIO()
        torch.save(to_plain_state({"a": a}), buf)
        buf.seek(0)
        b = from_plain_state(torch.load(buf, weights_only=True))["a"]
        assert b.shape == a.shape and b.dtype == a.dtype and np.array_equal(a, b)

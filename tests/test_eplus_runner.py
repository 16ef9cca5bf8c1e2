"""The EnergyPlus runner's waits are bounded and buildings clean up after themselves.

Real EnergyPlus 25.2 runs (the shipped Offices building, one day); a hung callback is
simulated by replacing the end-of-timestep callback with one that blocks."""

import threading
import time

import numpy as np
import pytest

pytest.importorskip("pyenergyplus")

from thesislib.envs.buildings import make_building  # noqa: E402
from thesislib.envs.buildings.eplus import EnergyPlusError, EnergyPlusSimulation  # noqa: E402


@pytest.fixture(scope="module")
def offices(tmp_path_factory):
    """One transitioned Offices building, its IDF reused by the tests below."""
    b = make_building("offices", days=1, workdir=tmp_path_factory.mktemp("offices"))
    yield b
    b.close()


def _sim(b, outdir, **kw) -> EnergyPlusSimulation:
    return EnergyPlusSimulation(b.idf, b.weather, outdir, variables={"T_out": b.sim.variables["T_out"]},
                                meters={}, actuators={}, **kw)


@pytest.mark.timeout(180)  # an unbounded wait would hang the suite: fail instead
def test_hung_callback_ends_with_a_clear_error_in_bounded_time(offices, tmp_path):
    sim = _sim(offices, tmp_path / "hung", stop_timeout_s=1.0)
    release = threading.Event()

    normal = sim._on_end

    def hang(state):  # once the run period has begun, a callback that never returns (until released)
        if sim._started:
            release.wait()
        normal(state)

    sim._on_end = hang  # looked up when start() registers the callbacks
    obs = sim.start()  # the warm-up days run under the default timeout
    assert "T_out" in obs
    sim.timeout_s = 2.0
    t0 = time.monotonic()
    with pytest.raises(EnergyPlusError, match=r"gave no state for 2 s .*abandoned: its thread did not stop within 1 s"):
        sim.step({})
    assert time.monotonic() - t0 < 2.0 + 1.0 + 2.0, "the timeout error must fire, not wait for the thread"
    assert sim.thread is None and len(sim.abandoned) == 1
    with pytest.raises(EnergyPlusError, match="never stopped"):
        sim.start()  # the abandoned thread still shares this object: refuse rather than mix runs
    sim.close()  # nothing left to stop: returns at once
    release.set()  # let the stuck thread go: it sees the stop request and ends
    sim.abandoned[0].join(timeout=30)
    assert not sim.abandoned[0].is_alive()


@pytest.mark.timeout(180)
def test_energyplus_stops_when_the_controller_stops_stepping(offices, tmp_path):
    sim = _sim(offices, tmp_path / "idle")
    sim.start()
    sim.timeout_s = 1.5
    sim.step({})
    time.sleep(2.5)  # EnergyPlus waits at most timeout_s for an action
    assert not sim.thread.is_alive()
    with pytest.raises(EnergyPlusError, match="no action came for 1.5 s"):
        sim.step({})
    sim.close()


def test_close_mid_run_is_quick_and_idempotent(offices, tmp_path):
    with _sim(offices, tmp_path / "mid", stop_timeout_s=10.0) as sim:
        sim.start()
        for _ in range(3):
            obs, done = sim.step({})
            assert not done
        thread = sim.thread
        t0 = time.monotonic()
        sim.close()
        assert time.monotonic() - t0 < 5.0 and not thread.is_alive()
        sim.close()
    assert sim.thread is None and not sim.abandoned


def test_building_closes_and_removes_its_temporary_folder_on_error():
    b = make_building("offices", days=1)
    workdir = b.workdir
    assert workdir.exists()
    with pytest.raises(ZeroDivisionError):
        with b:
            b.reset()
            b.step(np.zeros(b.action_dim))
            thread = b.sim.thread
            1 / 0
    assert not thread.is_alive(), "EnergyPlus stopped when the block failed"
    assert not workdir.exists(), "the temporary work folder is removed"
    with pytest.raises(RuntimeError, match="was closed"):
        b.reset()
    b.close()  # idempotent


def test_given_workdir_is_kept(tmp_path):
    with make_building("offices", days=1, workdir=tmp_path / "kept") as b:
        assert b.idf.exists()
    assert (tmp_path / "kept" / b.idf.name).exists()


def test_timeouts_must_be_positive(offices, tmp_path):
    with pytest.raises(ValueError, match="timeouts must be positive"):
        _sim(offices, tmp_path, timeout_s=0)

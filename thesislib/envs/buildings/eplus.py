"""A small stepping interface to EnergyPlus 25.2 through its Python API.

EnergyPlus runs the simulation loop itself, so it runs in a background thread and hands
control to Python at every zone timestep through a callback; two queues pass the
observations out and the actuator values in. One episode is one EnergyPlus run:

* :meth:`EnergyPlusSimulation.start` returns the state at the beginning of the run
  period (after the warm-up days);
* :meth:`EnergyPlusSimulation.step` sets the actuators for the next timestep, lets
  EnergyPlus simulate it, and returns the state at its end, with ``done`` after the
  period's last timestep (so a period of ``n`` timesteps has exactly ``n`` steps).

A run that fails (EnergyPlus fatal error, an output variable or actuator the building
does not have) raises :class:`EnergyPlusError` with EnergyPlus's own messages from
``eplusout.err`` instead of leaving the caller waiting on a queue.

Every wait is bounded: the caller waits at most ``timeout_s`` for EnergyPlus's next state
(then the run is stopped and :class:`EnergyPlusError` raised), EnergyPlus waits at most
``timeout_s`` for the caller's next action (then it stops itself), and :meth:`close`
waits at most ``stop_timeout_s`` for the thread to end. A thread that does not end (stuck
inside EnergyPlus or a callback) is left behind as a daemon thread with its EnergyPlus
state, never freed under it, and reported.
"""

from __future__ import annotations

import queue
import threading
import time
import warnings
from pathlib import Path

RUN_PERIOD_WEATHER = 3  # EnergyPlus's KindOfSim::RunPeriodWeather


class EnergyPlusError(RuntimeError):
    pass


def fatal_messages(err_file: Path, limit: int = 12) -> str:
    """The Severe/Fatal lines (and their continuation lines) of an ``eplusout.err``."""
    if not err_file.exists():
        return f"(no {err_file.name} was written)"
    out, keep = [], False
    for line in err_file.read_text(errors="replace").splitlines():
        if "** Severe  **" in line or "**  Fatal  **" in line:
            keep = True
        elif "** Warning **" in line:
            keep = False
        if keep and ("**" in line):
            out.append(line.strip())
    return "\n".join(out[-limit:]) or "(no severe or fatal messages)"


class EnergyPlusSimulation:
    """One EnergyPlus run, stepped one zone timestep at a time.

    ``variables``: key -> (output variable name, key value); ``meters``: key -> meter
    name; ``actuators``: key -> (component type, control type, key). Observations are
    dicts of those keys plus ``day_of_year``, ``hour``, ``minutes``.
    """

    def __init__(self, building: str | Path, weather: str | Path, outdir: str | Path, *,
                 variables: dict[str, tuple[str, str]], meters: dict[str, str],
                 actuators: dict[str, tuple[str, str, str]], optional_meters: tuple[str, ...] = (),
                 timeout_s: float = 600.0, stop_timeout_s: float = 30.0):
        self.building, self.weather, self.outdir = Path(building), Path(weather), Path(outdir)
        for p, what in ((self.building, "building file"), (self.weather, "weather file")):
            if not p.exists():
                raise FileNotFoundError(f"{what} {p} not found")
        self.variables, self.meters, self.actuators = dict(variables), dict(meters), dict(actuators)
        self.optional_meters = set(optional_meters)
        """Meters that read 0 when the building has none (a building without gas)."""
        if timeout_s <= 0 or stop_timeout_s <= 0:
            raise ValueError(f"timeouts must be positive (timeout_s={timeout_s}, stop_timeout_s={stop_timeout_s})")
        self.timeout_s, self.stop_timeout_s = timeout_s, stop_timeout_s
        self.thread: threading.Thread | None = None
        self.abandoned: list[threading.Thread] = []
        """EnergyPlus threads that did not stop when asked (see :meth:`close`)."""

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        # while an error propagates, a run that will not stop only warns
        self.close(raise_on_timeout=exc_type is None)

    # ------------------------------------------------------------- EnergyPlus side
    def _read(self, state) -> dict:
        ex = self.api.exchange
        obs = {k: ex.get_variable_value(state, h) for k, h in self._vh.items()}
        obs |= {k: ex.get_meter_value(state, h) if h >= 0 else 0.0 for k, h in self._mh.items()}
        obs |= {"day_of_year": ex.day_of_year(state), "hour": ex.hour(state), "minutes": ex.minutes(state)}
        return obs

    def _handles(self, state) -> bool:
        ex = self.api.exchange
        self._vh = {k: ex.get_variable_handle(state, *v) for k, v in self.variables.items()}
        self._mh = {k: ex.get_meter_handle(state, m) for k, m in self.meters.items()}
        self._ah = {k: ex.get_actuator_handle(state, *a) for k, a in self.actuators.items()}
        missing = [f"variable {self.variables[k]}" for k, h in self._vh.items() if h < 0]
        missing += [f"meter {self.meters[k]}" for k, h in self._mh.items() if h < 0 and k not in self.optional_meters]
        missing += [f"actuator {self.actuators[k]}" for k, h in self._ah.items() if h < 0]
        if missing:
            self._error = f"{self.building.name} has no " + ", ".join(missing)
            self.api.runtime.stop_simulation(state)
            return False
        return True

    def _exchange(self, state) -> None:
        """Hand the current state out, wait (bounded) for the actuator values, set them."""
        self._out.put(self._read(state))
        try:
            values = self._in.get(timeout=self.timeout_s)
        except queue.Empty:  # the controller went away without closing the run
            self._error = (f"no action came for {self.timeout_s:g} s ({self.building.name}): "
                           "EnergyPlus stopped itself")
            values = None
        if values is None:  # closed early
            self.api.runtime.stop_simulation(state)
            return
        for k, v in values.items():
            self.api.exchange.set_actuator_value(state, self._ah[k], float(v))

    def _in_run_period(self, state) -> bool:
        ex = self.api.exchange
        return (ex.api_data_fully_ready(state) and not ex.warmup_flag(state)
                and ex.kind_of_sim(state) == RUN_PERIOD_WEATHER)

    def _on_begin(self, state) -> None:
        if self._stopping:
            self.api.runtime.stop_simulation(state)
            return
        if self._started or not self._in_run_period(state):
            return
        if self._vh is None and not self._handles(state):
            return
        self._started = True
        self._exchange(state)  # the initial state and the first action

    def _on_end(self, state) -> None:
        if self._stopping:
            self.api.runtime.stop_simulation(state)
            return
        if not self._started:
            return
        self._exchange(state)

    def _run(self, args: list[str]) -> None:
        try:
            self._rc = self.api.runtime.run_energyplus(self.state, args)
        finally:
            self._out.put(None)

    # ------------------------------------------------------------------ Python side
    def _next(self):
        try:
            item = self._out.get(timeout=self.timeout_s)
        except queue.Empty:
            stopped = self._stop()
            raise EnergyPlusError(
                f"EnergyPlus gave no state for {self.timeout_s:g} s ({self.building.name}) and was "
                + ("stopped" if stopped else f"abandoned: its thread did not stop within {self.stop_timeout_s:g} s")
                + f"; see {self.outdir / 'eplusout.err'}") from None
        if item is None:
            self.thread.join(timeout=self.stop_timeout_s)  # it has just put its last item
            if self._error:
                raise EnergyPlusError(self._error)
            if self._rc != 0:
                raise EnergyPlusError(f"EnergyPlus failed on {self.building.name} (exit code {self._rc}):\n"
                                      + fatal_messages(self.outdir / "eplusout.err"))
        return item

    def start(self) -> dict:
        from pyenergyplus.api import EnergyPlusAPI

        self.close()
        if self.abandoned:  # its callbacks would share this object's queues with a new run
            raise EnergyPlusError(f"an earlier run of {self.building.name} never stopped; "
                                  "make a new EnergyPlusSimulation (or building)")
        self.outdir.mkdir(parents=True, exist_ok=True)
        self.api = EnergyPlusAPI()
        self.state = self.api.state_manager.new_state()
        self.api.runtime.set_console_output_status(self.state, False)
        for name, key in self.variables.values():
            self.api.exchange.request_variable(self.state, name, key)
        self._out, self._in = queue.Queue(), queue.Queue()
        self._vh = self._mh = self._ah = None
        self._started = self._stopping = False
        self._error, self._rc = None, None
        self.api.runtime.callback_begin_zone_timestep_before_init_heat_balance(self.state, self._on_begin)
        self.api.runtime.callback_end_zone_timestep_after_zone_reporting(self.state, self._on_end)
        args = ["-d", str(self.outdir), "-w", str(self.weather), str(self.building)]
        self.thread = threading.Thread(target=self._run, args=(args,), daemon=True, name="energyplus")
        self.thread.start()
        obs = self._next()
        if obs is None:
            raise EnergyPlusError(f"{self.building.name}: the run period has no timesteps")
        return obs

    def step(self, values: dict[str, float]) -> tuple[dict | None, bool]:
        """Apply ``values`` for the next timestep; returns its end state (None when the
        run period is over) and whether the run is over."""
        if self.thread is None:
            raise RuntimeError("call start() first")
        self._in.put(values)
        obs = self._next()
        return obs, obs is None

    def _stop(self) -> bool:
        """Ask the run to stop and wait at most ``stop_timeout_s``; free its EnergyPlus
        state if it stopped. Returns whether it stopped (a thread that did not is kept in
        :attr:`abandoned`, its state never freed under it)."""
        thread = self.thread
        if thread is None:
            return True
        self._stopping = True
        deadline = time.monotonic() + self.stop_timeout_s
        while thread.is_alive() and time.monotonic() < deadline:
            self._in.put(None)
            thread.join(timeout=min(0.2, max(0.0, deadline - time.monotonic())))
        self.thread = None
        if thread.is_alive():
            self.abandoned.append(thread)
            return False
        self.api.state_manager.delete_state(self.state)
        return True

    def close(self, *, raise_on_timeout: bool = True) -> None:
        """End the run (if one is going) and free its state; waits at most
        ``stop_timeout_s``. A run that does not stop raises :class:`EnergyPlusError`
        (or, with ``raise_on_timeout=False``, warns). Idempotent."""
        if self._stop():
            return
        msg = (f"EnergyPlus ({self.building.name}) did not stop within {self.stop_timeout_s:g} s of being "
               "asked; its thread was left running (a daemon thread: it ends with the process)")
        if raise_on_timeout:
            raise EnergyPlusError(msg)
        warnings.warn(msg, RuntimeWarning, stacklevel=2)

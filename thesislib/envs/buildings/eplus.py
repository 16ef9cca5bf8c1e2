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
"""

from __future__ import annotations

import queue
import threading
import time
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
                 timeout_s: float = 600.0):
        self.building, self.weather, self.outdir = Path(building), Path(weather), Path(outdir)
        for p, what in ((self.building, "building file"), (self.weather, "weather file")):
            if not p.exists():
                raise FileNotFoundError(f"{what} {p} not found")
        self.variables, self.meters, self.actuators = dict(variables), dict(meters), dict(actuators)
        self.optional_meters = set(optional_meters)
        """Meters that read 0 when the building has none (a building without gas)."""
        self.timeout_s = timeout_s
        self.thread: threading.Thread | None = None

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
        """Hand the current state out, wait for the actuator values, set them."""
        self._out.put(self._read(state))
        values = self._in.get()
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
        if self._started or self._stopping or not self._in_run_period(state):
            return
        if self._vh is None and not self._handles(state):
            return
        self._started = True
        self._exchange(state)  # the initial state and the first action

    def _on_end(self, state) -> None:
        if not self._started or self._stopping:
            return
        self._exchange(state)

    def _run(self, args: list[str]) -> None:
        try:
            self._rc = self.api.runtime.run_energyplus(self.state, args)
        finally:
            self._out.put(None)

    # ------------------------------------------------------------------ Python side
    def _next(self):
        deadline = time.monotonic() + self.timeout_s
        while True:
            try:
                item = self._out.get(timeout=0.5)
                break
            except queue.Empty:
                if time.monotonic() > deadline:
                    self.close()
                    raise EnergyPlusError(f"EnergyPlus gave no state for {self.timeout_s:.0f} s "
                                          f"({self.building.name}); see {self.outdir / 'eplusout.err'}")
        if item is None:
            self.thread.join()
            if self._error:
                raise EnergyPlusError(self._error)
            if self._rc != 0:
                raise EnergyPlusError(f"EnergyPlus failed on {self.building.name} (exit code {self._rc}):\n"
                                      + fatal_messages(self.outdir / "eplusout.err"))
        return item

    def start(self) -> dict:
        from pyenergyplus.api import EnergyPlusAPI

        self.close()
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

    def close(self) -> None:
        if self.thread is None:
            return
        self._stopping = True
        while self.thread.is_alive():
            self._in.put(None)
            self.thread.join(timeout=0.2)
        self.api.state_manager.delete_state(self.state)
        self.thread = None

"""The thesis's three Energym buildings (Chapter 5, Appendix A) on EnergyPlus 25.2.

Energym (Scharnhorst et al., 2021) ships its buildings as EnergyPlus 9.5 inputs driven
through an FMU. Here each is transitioned to 25.2 (:mod:`.transition`), its FMU inputs
become ``Schedule:Constant`` objects set through the EnergyPlus API every 10 minutes,
and it is stepped by :class:`~.eplus.EnergyPlusSimulation` behind the same interface as
the default building (:class:`~.office.OfficeBuilding`).

The three buildings' IDFs and their two weather files ship with the package
(:data:`SHIPPED_DIR`, copied unmodified from Energym under its BSD-3 licence; the folder's
``README.md`` names the repository and commit). ``energym_dir=`` or ``$THESISLIB_ENERGYM``
points at another copy instead (an Energym checkout's ``simulation/energyplus`` folder, or
any folder holding the ``.idf`` and ``.epw`` files; they are found recursively). A file
missing from the folder in use is an error: there is no fallback from one folder to another.

Controls (Energym's FMU inputs; the thesis's action spaces), with Energym's bounds and
defaults (:func:`control_range`, :func:`control_default`): zone thermostat setpoints in
[16, 26] C (default 20), the Mixed-Use AHUs' flow-rate setpoints in [0, 1] (default 1)
and temperature setpoints in [10, 30] C (default 20; the IDF's own initial values, 18
and 38.4 C, are not used: 38.4 lies outside Energym's bounds). The Offices' heating and
cooling availability switches stay on (the thesis's Offices action space is its 14
thermostats), and the Seminar Centre's grid-CO2 input is fed the grid carbon intensity.

Comfort zones (reward and infraction metric): the zones named after a thermostat
control, as Energym's controlled-zone temperature outputs (:func:`.interface.comfort_zones`):
Mixed-Use's 8 (TZ2-TZ5, TZ8-TZ11 for Z02-Z05, Z08-Z11; TZ1, TZ12 and TZ6, TZ7 share the
Z03 and Z05 thermostats and TZ6/TZ7 have no Energym output), all 14 Offices zones and all
18 Seminar Centre zones (one thermostat each).

Building-specific edits the transition makes, each reported in :attr:`EnergymBuilding.report`:

* Mixed-Use: EnergyPlus 25.2 rejects the VRF outdoor unit's ``Scheduled`` master
  thermostat priority although its IDD lists it (EnergyPlus issue #11610, fixed after
  25.2), so it becomes ``LoadPriority`` (the operating mode follows the larger of the
  zones' heating and cooling loads, which is what the schedule's summer/winter split
  approximates).
"""

from __future__ import annotations

import os
import re
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .eplus import EnergyPlusSimulation
from . import interface
from .reward import PHI
from .transition import IdfObject, TransitionReport, transition, write_idf

ENERGYM_ENV = "THESISLIB_ENERGYM"
#: the Energym files shipped as package data (three IDFs, two EPWs, Energym's licence)
SHIPPED_DIR = Path(__file__).parent / "data" / "energym"
STEPS_PER_HOUR = interface.STEPS_PER_HOUR  # set once, by interface.CONTROL_STEP_MINUTES
#: Energym's Offices heat and cool through district water loops; their energy is counted
#: as the grid electricity a heat pump / chiller with this COP would draw for it
DISTRICT_COP = 3.0


@dataclass(frozen=True)
class EnergymSpec:
    idf: str
    weather: str
    grid: str
    """Grid whose carbon intensity the building sees (shipped series, :mod:`.carbon`)."""
    fixed_inputs: tuple[tuple[str, float], ...] = ()
    """FMU inputs held at a value (not part of the action)."""
    carbon_input: str | None = None
    """FMU input fed the grid carbon intensity every step."""
    outdoor_t: tuple[float, float] = (-10.0, 40.0)
    """Bounds of the outdoor temperature (Energym's Ext_T for Athens)."""
    peak_kw: float = 100.0
    """Upper bound of the building's electricity draw, kW (an observation bound, see
    :func:`.interface.obs_bounds`; Mixed-Use: twice Energym's 50 kW Fa_Pw_All bound, as
    the plant's electricity is added here)."""


BUILDINGS = {
    "mixed_use": EnergymSpec("MixedUse_ahu.idf", "GRC_Athens.167160_IWEC.epw", "GR"),
    "offices": EnergymSpec("Offices_Thermostat.idf", "GRC_Athens.167160_IWEC.epw", "GR",
                           fixed_inputs=(("Bd_Heating_onoff_sp", 1.0), ("Bd_Cooling_onoff_sp", 1.0))),
    "seminar_centre": EnergymSpec("Seminarcenter_Thermostat.idf", "DNK_BILLUND_061040-IW2.epw", "DK",
                                  carbon_input="Grid_CO2_sp", outdoor_t=(-30.0, 40.0), peak_kw=200.0),
}


def is_flow(fmu_name: str) -> bool:
    """Whether an Energym input is an air handler's flow rate (Mixed-Use's Bd_Fl_AHU<n>_sp)."""
    return re.fullmatch(r"Bd_Fl_AHU\d_sp", fmu_name) is not None


def control_range(fmu_name: str) -> tuple[float, float]:
    if re.fullmatch(r"Z\d+_T_Thermostat_sp", fmu_name):
        return 16.0, 26.0
    if is_flow(fmu_name):
        return 0.0, 1.0
    if re.fullmatch(r"Bd_T_AHU\d_sp", fmu_name):
        return 10.0, 30.0
    raise ValueError(f"no range known for the Energym input {fmu_name!r}")


def control_default(fmu_name: str) -> float:
    """Energym's default value of an input (its INPUTS_SPECS): 20 C setpoints, flow 1."""
    control_range(fmu_name)  # an unknown input is an error
    return 1.0 if is_flow(fmu_name) else 20.0


def _source(path: str | os.PathLike | None) -> tuple[Path, str]:
    """The folder the building files are read from, and where that choice came from."""
    if path:
        return Path(path), "energym_dir="
    if os.environ.get(ENERGYM_ENV):
        return Path(os.environ[ENERGYM_ENV]), f"${ENERGYM_ENV}"
    return SHIPPED_DIR, "the files shipped with thesislib"


def find_energym_dir(path: str | os.PathLike | None = None) -> Path:
    """``path``, else ``$THESISLIB_ENERGYM``, else the shipped copy (:data:`SHIPPED_DIR`)."""
    found, origin = _source(path)
    if not found.is_dir():
        raise FileNotFoundError(f"{found} ({origin}) is not a folder"
                                + ("" if origin.startswith("the files") else
                                   f"; unset {ENERGYM_ENV} to use the buildings shipped with thesislib"))
    return found


def _find(root: Path, name: str, origin: str = "") -> Path:
    hits = sorted(root.rglob(name))
    if not hits:
        where = f" ({origin})" if origin else ""
        hint = ("the package's data files are incomplete: reinstall thesislib" if root == SHIPPED_DIR else
                f"is it an Energym checkout (simulation/energyplus)? Unset {ENERGYM_ENV} (and energym_dir=) "
                "to use the buildings shipped with thesislib")
        raise FileNotFoundError(f"{name} not found under {root}{where}: {hint}")
    return hits[0]


def building_files(name: str, energym_dir: str | os.PathLike | None = None) -> tuple[Path, Path]:
    """The (IDF, weather file) of Energym building ``name`` in the folder in use; a missing
    file is a :class:`FileNotFoundError` naming it and the folder."""
    if name not in BUILDINGS:
        raise ValueError(f"unknown Energym building {name!r}; choose from {sorted(BUILDINGS)}")
    root = find_energym_dir(energym_dir)
    origin = _source(energym_dir)[1]
    spec = BUILDINGS[name]
    return _find(root, spec.idf, origin), _find(root, spec.weather, origin)


def _set_fields(obj: IdfObject, **fields: str) -> None:
    for name, value in fields.items():
        key = name.replace("_", " ").lower()
        idx = [i for i, n in enumerate(obj.names) if n and n.lower() == key]
        if not idx:
            raise KeyError(f"{obj.type} has no field {name!r}")
        obj.values[idx[0]] = value


#: EnergyPlus ends a run with a fatal error when a Fan:OnOff's efficiency-ratio curve
#: returns less than this. The Offices' curve is y = x of the speed ratio, so a fan coil
#: that barely runs (some action sequences reach it) ended 3 of 15 ten-day runs.
FAN_EFFICIENCY_RATIO_FLOOR = 0.01


def floor_fan_efficiency_curves(objects: list[IdfObject], report: TransitionReport) -> None:
    """Give every curve named as a Fan:OnOff's "efficiency ratio function of speed ratio"
    a minimum output of :data:`FAN_EFFICIENCY_RATIO_FLOOR` (where it has none or a lower
    one). Below the floor the fan's power (design power x power ratio / efficiency ratio)
    is a fraction of a tiny flow's, so the change is that small; the run no longer stops."""
    field = "fan efficiency ratio function of speed ratio curve name"
    names = {o.values[i].lower() for o in objects if o.type.lower() == "fan:onoff"
             for i, n in enumerate(o.names) if n and n.lower() == field and i < len(o.values) and o.values[i]}
    for obj in objects:
        if not obj.type.lower().startswith("curve:") or obj.name.lower() not in names:
            continue
        fields = [n.lower() if n else "" for n in obj.names]
        if "maximum value of x" not in fields:
            raise ValueError(f"{obj.type} {obj.name}: no 'Maximum Value of x' field to place a minimum output after")
        i = fields.index("maximum value of x") + 1
        while len(obj.values) <= i:
            obj.values.append("")
            obj.names.append(None)
        current = obj.values[i].strip()
        if current and float(current) >= FAN_EFFICIENCY_RATIO_FLOOR:
            continue
        obj.values[i], obj.names[i] = f"{FAN_EFFICIENCY_RATIO_FLOOR:g}", "Minimum Curve Output"
        report.edits.append(f"{obj.type} {obj.name}: minimum curve output {FAN_EFFICIENCY_RATIO_FLOOR:g} (a fan "
                            "efficiency ratio below it ends the run with a fatal error)")


def prepare(objects: list[IdfObject], *, start: tuple[int, int], days: int, report: TransitionReport
            ) -> list[IdfObject]:
    """Run period, 10-minute timesteps, no sizing-period runs, the Mixed-Use VRF fix and
    the fan efficiency-ratio floor (:func:`floor_fan_efficiency_curves`)."""
    floor_fan_efficiency_curves(objects, report)
    day, month = start
    end = np.datetime64(f"2017-{month:02d}-{day:02d}") + np.timedelta64(days - 1, "D")
    if str(end)[:4] != "2017":
        raise ValueError(f"{days} days from {day}/{month} run past the end of the weather year")
    for obj in objects:
        t = obj.type.lower()
        if t == "runperiod":
            _set_fields(obj, begin_month=str(month), begin_day_of_month=str(day), end_month=str(int(str(end)[5:7])),
                        end_day_of_month=str(int(str(end)[8:10])))
        elif t == "timestep":
            obj.values[0] = str(STEPS_PER_HOUR)
        elif t == "simulationcontrol":
            _set_fields(obj, run_simulation_for_sizing_periods="No", run_simulation_for_weather_file_run_periods="Yes")
        elif t == "airconditioner:variablerefrigerantflow":
            i = obj.names.index("Master Thermostat Priority Control Type")
            if obj.values[i].lower() == "scheduled":
                obj.values[i] = "LoadPriority"
                report.edits.append(f"{obj.name}: master thermostat priority Scheduled -> LoadPriority "
                                    "(EnergyPlus 25.2 rejects Scheduled, issue #11610)")
    return objects


def thermostat_zones(objects: list[IdfObject], schedule: str) -> list[str]:
    """Zones whose dual-setpoint thermostat follows ``schedule``."""
    setpoints = {o.name for o in objects if o.type == "ThermostatSetpoint:DualSetpoint" and schedule in o.values[1:]}
    return [o.values[1] for o in objects if o.type == "ZoneControl:Thermostat"
            and any(v in setpoints for v in o.values[3:])]


class EnergymBuilding:
    """One Energym building for ``days`` days from ``start`` (day, month), 10-minute steps.

    Observation: comfort-zone air temperatures and relative humidities, outdoor
    temperature, humidity and direct solar radiation, sin/cos of hour and day of year,
    grid carbon intensity, and the last step's HVAC and plant electricity (with district
    heating/cooling at :data:`DISTRICT_COP`) and natural gas, in kWh.
    Reward: Appendix A (+ gas, see :mod:`.reward`).
    """

    def __init__(self, name: str, *, days: int = 2, start: tuple[int, int] = (1, 1),
                 energym_dir: str | os.PathLike | None = None, carbon: np.ndarray | None = None,
                 phi: float = PHI, workdir: str | os.PathLike | None = None, seed: int = 0):
        if name not in BUILDINGS:
            raise ValueError(f"unknown Energym building {name!r}; choose from {sorted(BUILDINGS)}")
        if carbon is not None and len(carbon) < 8760:
            raise ValueError("carbon intensity must be an hourly series of (at least) one year")
        from .office import eplus_path

        os.environ.setdefault("EPLUS_PATH", eplus_path())
        self.name, self.spec, self.days, self.phi = name, BUILDINGS[name], days, phi
        src, self.weather = building_files(name, energym_dir)
        # a temporary work folder (no workdir given) is removed by close()
        self._tmp = None if workdir else tempfile.TemporaryDirectory(prefix=f"thesislib-{name}-")
        self.workdir = Path(workdir or self._tmp.name)
        try:
            self._setup(src, start, days, carbon)
        except BaseException:
            self.close()
            raise

    def _setup(self, src: Path, start: tuple[int, int], days: int, carbon: np.ndarray | None) -> None:
        name = self.name
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.idf = self.workdir / f"{name}-25.2.idf"
        objects, self.report, inputs = transition(src)
        write_idf(prepare(objects, start=start, days=days, report=self.report), self.idf)
        fixed = dict(self.spec.fixed_inputs)
        self.controls = [k for k in inputs if k not in fixed and k != self.spec.carbon_input]
        self.ranges = np.array([control_range(k) for k in self.controls])
        self.lo, self.hi = self.ranges[:, 0], self.ranges[:, 1]
        self.thermostats = np.array(["Thermostat" in k for k in self.controls])
        self.flows = np.array([is_flow(k) for k in self.controls])
        served = {k: thermostat_zones(objects, inputs[k]["schedule"]) for k in np.array(self.controls)[self.thermostats]}
        self.zones = sorted({z for zs in served.values() for z in zs}, key=_natural)
        self._served = [[self.zones.index(z) for z in zs] for zs in served.values()]
        self.initial_setpoints = np.array([inputs[k]["initial"] for k in self.controls])
        self.default_setpoints = np.array([control_default(k) for k in self.controls])
        self.comfort = interface.comfort_zones(self.zones, [k for k, t in zip(self.controls, self.thermostats) if t])
        if carbon is None:
            from .carbon import carbon_intensity

            carbon = carbon_intensity(self.spec.grid)
        self.carbon = np.asarray(carbon, float)
        variables = {f"T_{z}": ("Zone Air Temperature", z) for z in self.zones}
        variables |= {f"RH_{z}": ("Zone Air Relative Humidity", z) for z in self.zones}
        variables |= {"T_out": ("Site Outdoor Air Drybulb Temperature", "Environment"),
                      "RH_out": ("Site Outdoor Air Relative Humidity", "Environment"),
                      "solar": ("Site Direct Solar Radiation Rate per Area", "Environment")}
        actuators = {k: ("Schedule:Constant", "Schedule Value", inputs[k]["schedule"])
                     for k in [*self.controls, *fixed, *([self.spec.carbon_input] if self.spec.carbon_input else [])]}
        self._fixed = fixed
        self.sim = EnergyPlusSimulation(self.idf, self.weather, self.workdir / "eplus", variables=variables,
                                        meters={"electricity": "Electricity:HVAC", "plant": "Electricity:Plant",
                                                "gas": "NaturalGas:Facility",
                                                "district_heating": "DistrictHeatingWater:Facility",
                                                "district_cooling": "DistrictCooling:Facility"},
                                        actuators=actuators,
                                        optional_meters=("plant", "gas", "district_heating", "district_cooling"))
        self.action_dim = len(self.controls)
        self.steps = days * 24 * STEPS_PER_HOUR
        self._t = 0

    # ------------------------------------------------------------------ interface
    @property
    def obs_dim(self) -> int:
        return interface.obs_dim(len(self.zones))

    @property
    def layout(self) -> dict:
        return interface.layout(len(self.zones), self.comfort, step_minutes=60 // STEPS_PER_HOUR)

    @property
    def obs_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return interface.obs_bounds(len(self.zones), outdoor_t=self.spec.outdoor_t, peak_kw=self.spec.peak_kw,
                                    gas_peak_kw=self.spec.peak_kw, step_minutes=60 // STEPS_PER_HOUR)

    def setpoints(self, action: np.ndarray) -> np.ndarray:
        return interface.scale_action(action, self.lo, self.hi, self.action_dim,
                                      f"{self.name} takes ({self.action_dim},): {', '.join(self.controls)}, "
                                      "each scaled to [-1, 1]")

    def thermostat_temperatures(self, zone_temperatures: np.ndarray) -> np.ndarray:
        """Mean temperature of the zones each thermostat control serves."""
        return np.array([np.mean(zone_temperatures[i]) for i in self._served])

    def _observe(self, v: dict) -> tuple[np.ndarray, dict]:
        temps = np.array([v[f"T_{z}"] for z in self.zones])
        hums = np.array([v[f"RH_{z}"] for z in self.zones])
        doy, hour = int(v["day_of_year"]), int(v["hour"])
        t_hour = hour + v["minutes"] / 60
        carbon = interface.carbon_at(self.carbon, doy, hour)
        district = (v["district_heating"] + v["district_cooling"]) / DISTRICT_COP
        elec, gas = (v["electricity"] + v["plant"] + district) / 3.6e6, v["gas"] / 3.6e6  # J per step -> kWh
        obs = interface.observation(temps, hums, v["T_out"], v["RH_out"], v["solar"], t_hour, doy, carbon, elec, gas)
        return obs, {"zone_temperatures": temps, "energy_kwh": elec, "gas_kwh": gas,
                                        "carbon": carbon, "day_of_year": doy, "hour": hour}

    def _inputs(self, setpoints: np.ndarray, carbon: float) -> dict:
        values = dict(zip(self.controls, setpoints)) | self._fixed
        if self.spec.carbon_input:
            values[self.spec.carbon_input] = carbon
        return values

    def reset(self):
        if self._closed:
            raise RuntimeError(f"the {self.name} building was closed (its work folder may be gone); make a new one")
        self._t = 0
        obs, info = self._observe(self.sim.start())
        self._carbon_now = info["carbon"]
        return obs, info

    def step(self, action):
        sp = self.setpoints(action)
        raw, over = self.sim.step(self._inputs(sp, self._carbon_now))
        if over:
            raise RuntimeError("the simulated period is over: call reset()")
        self._t += 1
        obs, info = self._observe(raw)
        self._carbon_now = info["carbon"]
        r, info = interface.score(info, self.phi, sp, self.comfort)
        truncated = self._t >= self.steps
        if truncated:
            self.sim.close()
        return obs, r, False, truncated, info

    _closed = False
    sim = None

    def close(self, *, raise_on_timeout: bool = True) -> None:
        """Stop EnergyPlus (a bounded wait, see :meth:`.EnergyPlusSimulation.close`) and
        remove the temporary work folder if the building made one. Idempotent."""
        self._closed = True
        try:
            if self.sim is not None:
                self.sim.close(raise_on_timeout=raise_on_timeout)
        finally:
            if self._tmp is not None:
                self._tmp.cleanup()

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        # while an error propagates, a simulation that will not stop only warns
        self.close(raise_on_timeout=exc_type is None)


def _natural(s: str):
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", s)]

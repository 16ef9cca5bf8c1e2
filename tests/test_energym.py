"""The thesis's Energym buildings: 9.5 -> 25.2 transition and 2-day simulations on EnergyPlus 25.2.

Uses the Energym files shipped with the package (or ``$THESISLIB_ENERGYM`` when set)."""

import hashlib
import os
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pyenergyplus")

from thesislib.envs.buildings import check_buildings, make_building  # noqa: E402
from thesislib.envs.buildings import transition as T  # noqa: E402
from thesislib.envs.buildings.energym import BUILDINGS, SHIPPED_DIR, EnergymBuilding, building_files  # noqa: E402

ENERGYM = Path(os.environ.get("THESISLIB_ENERGYM") or SHIPPED_DIR)

SAMPLE_95 = """
  Version,9.5;
  BuildingSurface:Detailed,
    Wall 1,                  !- Name
    Wall,                    !- Surface Type
    EXT WALL,                !- Construction Name
    TZ1,                     !- Zone Name
    Outdoors,                !- Outside Boundary Condition
    ,                        !- Outside Boundary Condition Object
    SunExposed,              !- Sun Exposure
    WindExposed,             !- Wind Exposure
    ,                        !- View Factor to Ground
    ,                        !- Number of Vertices
    0,0,3,  !- X,Y,Z ==> Vertex 1 {m}
    0,0,0,  !- X,Y,Z ==> Vertex 2 {m}
    5,0,0,  !- X,Y,Z ==> Vertex 3 {m}
    5,0,3;  !- X,Y,Z ==> Vertex 4 {m}
  EnvironmentalImpactFactors,
    0.3,                     !- District Heating Efficiency
    3.0,                     !- District Cooling COP {W/W}
    0.25,                    !- Steam Conversion Efficiency
    80.7272,                 !- Total Carbon Equivalent Emission Factor From N2O {kg/kg}
    6.2727,                  !- Total Carbon Equivalent Emission Factor From CH4 {kg/kg}
    0.2727;                  !- Total Carbon Equivalent Emission Factor From CO2 {kg/kg}
  HeatExchanger:AirToAir:SensibleAndLatent,
    HX,                      !- Name
    ,                        !- Availability Schedule Name
    1.0,                     !- Nominal Supply Air Flow Rate {m3/s}
    0.8,                     !- Sensible Effectiveness at 100% Heating Air Flow {dimensionless}
    0.0,                     !- Latent Effectiveness at 100% Heating Air Flow {dimensionless}
    0.8,                     !- Sensible Effectiveness at 75% Heating Air Flow {dimensionless}
    0.0,                     !- Latent Effectiveness at 75% Heating Air Flow {dimensionless}
    0.6,                     !- Sensible Effectiveness at 100% Cooling Air Flow {dimensionless}
    0.0,                     !- Latent Effectiveness at 100% Cooling Air Flow {dimensionless}
    0.75,                    !- Sensible Effectiveness at 75% Cooling Air Flow {dimensionless}
    0.0,                     !- Latent Effectiveness at 75% Cooling Air Flow {dimensionless}
    In1, Out1, In2, Out2;    !- Supply Air Inlet Node Name
  ExternalInterface,
    FunctionalMockupUnitExport;  !- Name of External Interface
  ExternalInterface:FunctionalMockupUnitExport:To:Schedule,
    TZ1_Tsp,                 !- Schedule Name
    Temperature,             !- Schedule Type Limits Names
    Z01_T_Thermostat_sp,     !- FMU Variable Name
    20;                      !- Initial Value
"""


@pytest.fixture(scope="module")
def idd():
    return T.idd_25_2()


def _by_type(objects, t):
    return [o for o in objects if o.type == t]


def test_transition_maps_fields_by_name(tmp_path, idd):
    src = tmp_path / "sample.idf"
    src.write_text(SAMPLE_95)
    report, inputs = T.transition_idf(src, tmp_path / "out.idf", idd=idd)
    out = T.parse_idf((tmp_path / "out.idf").read_text())
    wall = _by_type(out, "BuildingSurface:Detailed")[0]
    spec = idd["buildingsurface:detailed"]
    assert wall.values[spec.fields.index("Zone Name")] == "TZ1"
    assert wall.values[spec.fields.index("Space Name")] == "", "new 25.2 field left at its default"
    assert wall.values[spec.fields.index("Outside Boundary Condition")] == "Outdoors"
    assert wall.values[-12:] == ["0", "0", "3", "0", "0", "0", "5", "0", "0", "5", "0", "3"]
    eif = _by_type(out, "EnvironmentalImpactFactors")[0]
    assert eif.values[idd["environmentalimpactfactors"].fields.index("District Heating Water Efficiency")] == "0.3"
    # the 75%-flow effectiveness becomes a linear curve through (0.75, e75/e100) and (1, 1)
    hx = _by_type(out, "HeatExchanger:AirToAir:SensibleAndLatent")[0]
    names = idd["heatexchanger:airtoair:sensibleandlatent"].fields
    curve_name = hx.values[names.index("Sensible Effectiveness of Cooling Air Flow Curve Name")]
    curve = next(o for o in out if o.type == "Curve:Linear" and o.name == curve_name)
    a, b = float(curve.values[1]), float(curve.values[2])
    assert a + b == pytest.approx(1.0) and a + 0.75 * b == pytest.approx(0.75 / 0.6)
    assert hx.values[names.index("Sensible Effectiveness of Heating Air Flow Curve Name")].endswith("Effectiveness")
    assert hx.values[names.index("Supply Air Inlet Node Name")] == "In1"
    assert hx.values[names.index("Exhaust Air Outlet Node Name")] == "Out2"
    # the FMU interface is gone; its input is a constant schedule at its initial value
    assert not [o for o in out if o.type.startswith("ExternalInterface")]
    sched = _by_type(out, "Schedule:Constant")[0]
    assert sched.values == ["TZ1_Tsp", "Temperature", "20"]
    assert inputs == {"Z01_T_Thermostat_sp": {"schedule": "TZ1_Tsp", "initial": 20.0}}
    assert _by_type(out, "Version")[0].values == ["25.2"]
    assert not report.dropped
    summary = report.summary()
    assert summary.startswith("0 dropped values") and "edit: FMU input Z01_T_Thermostat_sp" in summary


def test_transition_rejects_bad_files(tmp_path, idd):
    with pytest.raises(FileNotFoundError, match="THESISLIB_ENERGYM"):
        T.transition_idf(tmp_path / "missing.idf", tmp_path / "o.idf", idd=idd)
    bad = tmp_path / "v8.idf"
    bad.write_text("Version,8.9;\nZone, Z1;\n")
    with pytest.raises(T.TransitionError, match="expected an EnergyPlus 9.5 file"):
        T.transition_idf(bad, tmp_path / "o.idf", idd=idd)
    cut = tmp_path / "cut.idf"
    cut.write_text("Version,9.5;\nZone,\n  Z1,  !- Name\n")
    with pytest.raises(T.TransitionError, match="truncated or corrupt"):
        T.transition_idf(cut, tmp_path / "o.idf", idd=idd)
    unknown = tmp_path / "unknown.idf"
    unknown.write_text("Version,9.5;\nNoSuch:Object,\n  A;  !- Name\n")
    with pytest.raises(T.TransitionError, match="does not exist in EnergyPlus 25.2"):
        T.transition_idf(unknown, tmp_path / "o.idf", idd=idd)


def test_unknown_building_and_missing_files(tmp_path, monkeypatch):
    with pytest.raises(ValueError, match="unknown building"):
        make_building("hospital")
    # an override folder without the building is an error, never a fallback to the shipped copy
    monkeypatch.setenv("THESISLIB_ENERGYM", str(tmp_path))
    with pytest.raises(FileNotFoundError, match=r"Offices_Thermostat.idf not found under .*\$THESISLIB_ENERGYM"):
        EnergymBuilding("offices")
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match=r"Offices_Thermostat.idf not found under .*\(energym_dir=\)"):
        EnergymBuilding("offices", energym_dir=tmp_path / "empty")
    monkeypatch.setenv("THESISLIB_ENERGYM", str(tmp_path / "nowhere"))
    with pytest.raises(FileNotFoundError, match="is not a folder; unset THESISLIB_ENERGYM"):
        check_buildings(["office_mediterranean", "mixed_use"])
    check_buildings(["office_mediterranean"])  # the OfficeMedium needs no Energym files
    (tmp_path / "MixedUse_ahu.idf").write_text("")
    monkeypatch.setenv("THESISLIB_ENERGYM", str(tmp_path))
    with pytest.raises(FileNotFoundError, match="GRC_Athens.167160_IWEC.epw not found"):
        check_buildings(["mixed_use"])
    with pytest.raises(ValueError, match="unknown building"):
        check_buildings(["mixed_use", "hospital"])


def test_shipped_files_are_the_recorded_energym_copy(monkeypatch):
    """The package ships the three buildings, their two weather files and Energym's
    licence, byte for byte the copy whose SHA-256 sums the provenance README records."""
    monkeypatch.delenv("THESISLIB_ENERGYM", raising=False)
    readme = (SHIPPED_DIR / "README.md").read_text()
    assert "https://github.com/bsl546/energym" in readme and "0133ca7a19d21352a427e1913755e1ebf6fd8bb6" in readme
    assert "Redistribution and use in source and binary forms" in (SHIPPED_DIR / "LICENSE.txt").read_text()
    files = {spec.idf for spec in BUILDINGS.values()} | {spec.weather for spec in BUILDINGS.values()}
    assert len(files) == 5
    for name in sorted(files | {"LICENSE.txt"}):
        digest = hashlib.sha256((SHIPPED_DIR / name).read_bytes()).hexdigest()
        assert f"`{name}` |" in readme and digest in readme, f"{name}: {digest} is not the recorded sum"
    assert sum((SHIPPED_DIR / f).stat().st_size for f in files) < 8_000_000
    for name in BUILDINGS:  # found without any environment variable
        idf, weather = building_files(name)
        assert idf.parent == SHIPPED_DIR and weather.parent == SHIPPED_DIR
    assert check_buildings(["mixed_use", "offices", "seminar_centre"]) == ["mixed_use", "offices", "seminar_centre"]


def test_shipped_files_are_package_data():
    """Every shipped Energym file matches a package-data pattern of pyproject.toml (so a
    wheel or a non-editable install carries it)."""
    import fnmatch
    import tomllib

    root = Path(__file__).resolve().parents[1]
    patterns = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]["thesislib"]
    shipped = sorted(p.relative_to(root / "thesislib").as_posix() for p in SHIPPED_DIR.iterdir() if p.is_file())
    assert len(shipped) == 7, shipped  # 3 IDFs, 2 EPWs, LICENSE.txt, README.md
    for name in shipped:
        assert any(fnmatch.fnmatch(name, pat) for pat in patterns), f"{name} is not package data"


def _run(b, action):
    obs, info = b.reset()
    temps, energy, rewards, done = [], [], [], False
    while not done:
        obs, r, term, trunc, info = b.step(action)
        done = term or trunc
        temps.append(info["zone_temperatures"].mean())
        energy.append(info["energy_kwh"] + info["gas_kwh"])
        rewards.append(r)
        assert np.all(np.isfinite(obs)) and obs.shape == (b.obs_dim,)
    b.close()
    return np.array(temps), np.array(energy), np.array(rewards)


@pytest.mark.parametrize("name,controls,cooled", [("mixed_use", 12, True), ("offices", 14, True),
                                                  ("seminar_centre", 18, False)])
def test_two_day_simulations_and_setpoints_move_temperatures(name, controls, cooled, tmp_path):
    """Each thesis building runs through the common interface on EnergyPlus 25.2, and
    16 C vs 26 C thermostats on two July days move the zones apart; the energy follows
    the plant (the Seminar Centre only heats)."""
    runs = {}
    for level in (-1.0, 1.0):
        b = EnergymBuilding(name, days=2, start=(10, 7), energym_dir=ENERGYM, workdir=tmp_path / f"{level}")
        assert b.action_dim == controls
        thermostats = np.array(["Thermostat" in c for c in b.controls])
        runs[level] = _run(b, np.where(thermostats, level, 0.0))
        assert len(runs[level][0]) == 2 * 24 * 6, "10-minute steps, exactly the period"
        assert 10 < runs[level][0].min() and runs[level][0].max() < 40
        assert np.all(runs[level][1] >= 0)
    cool, warm = runs[-1.0], runs[1.0]
    assert cool[0][-144:].mean() < warm[0][-144:].mean() - 1.0
    if cooled:
        assert cool[1].sum() > warm[1].sum(), "cooling a summer building to 16 C costs more energy"
    else:
        assert warm[1].sum() > cool[1].sum(), "heating to 26 C costs more than letting it float"
    with pytest.raises(ValueError, match=r"each scaled to \[-1, 1\]"):
        b.setpoints(np.zeros(3))


def test_energym_fatal_error_surfaces(tmp_path):
    from thesislib.envs.buildings.eplus import EnergyPlusError, EnergyPlusSimulation

    b = EnergymBuilding("offices", days=1, energym_dir=ENERGYM, workdir=tmp_path)
    broken = tmp_path / "broken.idf"
    broken.write_text(b.idf.read_text().replace("Zone,\n", "Zone,\n    ,\n", 1))
    sim = EnergyPlusSimulation(broken, b.weather, tmp_path / "out", variables={}, meters={}, actuators={})
    with pytest.raises(EnergyPlusError, match="Severe|Fatal"):
        sim.start()
    sim = EnergyPlusSimulation(b.idf, b.weather, tmp_path / "out2", variables={"x": ("No Such Variable", "TZ_01")},
                               meters={}, actuators={})
    with pytest.raises(EnergyPlusError, match="has no variable"):
        sim.start()


def test_registered_buildings_are_the_thesis_buildings():
    """The registry holds exactly the buildings of the thesis's Chapter 5 results table
    (read from the reference data, not a copy of the registry), and each sees the carbon
    intensity of the country its weather file is from."""
    from thesislib.reference import thesis_reported

    thesis = set(thesis_reported(chapter=5, artefact="table:chapter5/results")["setting"])
    ours = {"Mixed-Use": "mixed_use", "Office": "offices", "Seminar Centre": "seminar_centre"}
    assert thesis == set(ours), "the thesis's table names other buildings"
    assert set(BUILDINGS) == set(ours.values())
    country = {"GRC": "GR", "DNK": "DK"}  # EnergyPlus weather files start with the ISO country
    for name, spec in BUILDINGS.items():
        assert spec.grid == country[spec.weather[:3]], name


def test_mixed_use_scores_its_eight_controlled_zones_and_keeps_energyms_bounds(tmp_path):
    """Comfort (reward and infraction metric) over Energym's 8 controlled-zone outputs
    (Z02-Z05, Z08-Z11 -> TZ2-TZ5, TZ8-TZ11), every zone still observed; AHU controls in
    Energym's bounds with Energym's defaults; observation bounds hold the observation."""
    from thesislib.envs.buildings.reward import PHI, emissions_term, temperature_term
    from thesislib.experiments.ch05 import AHU_BUILDINGS

    with EnergymBuilding("mixed_use", days=1, energym_dir=ENERGYM, workdir=tmp_path) as b:
        assert [b.zones[i] for i in b.comfort] == ["TZ2", "TZ3", "TZ4", "TZ5", "TZ8", "TZ9", "TZ10", "TZ11"]
        assert b.layout["zone_temperatures"] == b.comfort and len(b.zones) == 12
        ahu = ~b.thermostats
        assert {tuple(r) for r in b.ranges[ahu]} == {(0.0, 1.0), (10.0, 30.0)}
        assert sorted(b.default_setpoints[ahu]) == [1.0, 1.0, 20.0, 20.0]
        assert (b.ranges[b.flows] == (0.0, 1.0)).all() and b.flows.sum() == 2, "the two AHU flow rates"
        assert "mixed_use" in AHU_BUILDINGS, "Chapter 5's frontier sweeps the AHUs where there are some"
        obs, info = b.reset()
        obs, r, *_, info = b.step(np.zeros(b.action_dim))
        assert info["comfort_temperatures"].shape == (8,)
        expect = emissions_term(info["energy_kwh"], info["carbon"], PHI, info["gas_kwh"]) + temperature_term(
            info["zone_temperatures"][b.comfort])
        assert r == pytest.approx(float(expect))
        low, high = b.obs_bounds
        assert low.shape == obs.shape and np.all(obs >= low) and np.all(obs <= high)
    with EnergymBuilding("offices", days=1, energym_dir=ENERGYM, workdir=tmp_path / "o") as b:
        assert len(b.comfort) == len(b.zones) == 14, "one thermostat per Offices zone: every zone"
        assert b.thermostats.all() and not b.flows.any() and "offices" not in AHU_BUILDINGS


def test_fan_efficiency_curves_get_the_floor_energyplus_needs():
    """A Fan:OnOff efficiency-ratio curve below 0.01 ends an EnergyPlus run (the Offices'
    y = x curve did, on some action sequences); the edit floors only such curves, once."""
    from thesislib.envs.buildings.energym import FAN_EFFICIENCY_RATIO_FLOOR, floor_fan_efficiency_curves

    fan = T.IdfObject("Fan:OnOff", ["F", "sched", "_power", "_eff"],
                      ["Name", "Availability Schedule Name", "Fan Power Ratio Function of Speed Ratio Curve Name",
                       "Fan Efficiency Ratio Function of Speed Ratio Curve Name"])
    eff = T.IdfObject("Curve:Linear", ["_eff", "0", "1", "0", "1"],
                      ["Name", "Coefficient1 Constant", "Coefficient2 x", "Minimum Value of x", "Maximum Value of x"])
    power = T.IdfObject("Curve:Linear", ["_power", "0", "1", "0", "1"], list(eff.names))
    high = T.IdfObject("Curve:Cubic", ["_eff2", "1", "0", "0", "0", "0", "1", "0.2"],
                       ["Name", "c1", "c2", "c3", "c4", "Minimum Value of x", "Maximum Value of x",
                        "Minimum Curve Output"])
    fan2 = T.IdfObject("Fan:OnOff", ["G", "s", "_power", "_eff2"], list(fan.names))
    report = T.TransitionReport()
    floor_fan_efficiency_curves([fan, fan2, eff, power, high], report)
    assert eff.values[5] == f"{FAN_EFFICIENCY_RATIO_FLOOR:g}" and eff.names[5] == "Minimum Curve Output"
    assert power.values == ["_power", "0", "1", "0", "1"], "the power-ratio curve is left alone"
    assert high.values[7] == "0.2", "a curve already floored higher is left alone"
    assert len(report.edits) == 1 and "_eff" in report.edits[0]
    floor_fan_efficiency_curves([fan, eff], report)
    assert len(eff.values) == 6 and len(report.edits) == 1, "applying it again changes nothing"


def test_only_the_offices_fan_curve_is_floored_in_the_shipped_buildings():
    from thesislib.envs.buildings.energym import floor_fan_efficiency_curves

    edits = {}
    for name in BUILDINGS:
        objects, report, _ = T.transition(building_files(name, None)[0])
        before = len(report.edits)
        floor_fan_efficiency_curves(objects, report)
        edits[name] = report.edits[before:]
    assert [len(edits[n]) for n in ("mixed_use", "offices", "seminar_centre")] == [0, 1, 0], edits
    assert "_Fan_Efficiency_inF_Flow" in edits["offices"][0]

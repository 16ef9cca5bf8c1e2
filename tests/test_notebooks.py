"""The chapter notebooks, executed for real through papermill at the smoke preset."""

import json
import os
import math
import time
from pathlib import Path

import jupytext
import pandas as pd
import pytest

from latexcheck import latex_problems
from thesislib import regenerate as RG
from thesislib.reference import thesis_reported

ROOT = Path(__file__).resolve().parents[1]

CH02_FIGURES = ["value_iteration", "control_sample_efficiency", "td3_overestimation", "successor_fb",
                "trajectory_stitching", "offline_continuum", "planners", "memory"]
CH02_VALUES = ["vi.iterations", "vi.bellman_residual", "vi.optimal_return",
               "control.final_return.Q-learning", "control.final_return.REINFORCE",
               "overestimation.bias.single critic", "overestimation.bias.clipped double-Q (TD3)",
               "successor.sr_error.goal (G)", "successor.sf_error.random",
               "fb.zero_shot_normalised_return", "fb.q_correlation",
               "stitching.q_learning_steps", "stitching.bc_expected_steps",
               "continuum.return.BC", "continuum.overestimation.Offline TD3 (naive)",
               "continuum.return.CQL", "planning.model_mse", "memory.success.GRU (memory)",
               "memory.success.MLP (memoryless)"]
CH02_CLAIMS = ["control.value_based_more_efficient", "overestimation.td3_reduces_bias",
               "fb.zero_shot", "stitching.q_stitches", "continuum.naive_overestimates",
               "continuum.middle_best", "planning.iterative_beats_rs", "memory.gru_solves"]
CH02_CHECKS = ["vi.fixed_point", "successor.sr_exact"]  # identities of the implementation


@pytest.fixture(scope="module")
def ch02(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("ch02")
    kw = dict(preset="smoke", chapters=[2], executor="local", out=tmp / "figures",
              build=tmp / "build", results=tmp / "results", progress=False)
    start = time.perf_counter()
    [first] = RG.regenerate(**kw)
    first_time = time.perf_counter() - start
    start = time.perf_counter()
    [second] = RG.regenerate(**kw)
    second_time = time.perf_counter() - start
    return tmp, first, second, first_time, second_time


@pytest.mark.notebook
def test_ch02_runs_at_smoke(ch02):
    tmp, first, second, *_ = ch02
    assert first.status == "ok", first.message
    assert second.status == "ok", second.message


@pytest.mark.notebook
def test_ch02_writes_every_figure_table_and_value(ch02):
    tmp = ch02[0]
    out = tmp / "figures" / "ch02"
    for name in CH02_FIGURES:
        for ext in (".pdf", ".png"):
            f = out / f"{name}{ext}"
            assert f.exists() and f.stat().st_size > 1000, f
    for table in ("offline_continuum", "planning", "verdicts"):
        assert (out / f"{table}.csv").exists() and (out / f"{table}.tex").exists()
    values = json.loads((out / "values.json").read_text())
    assert values["preset"] == "smoke" and values["chapter"] == 2
    for key in CH02_VALUES:
        assert key in values["values"], key
        v = values["values"][key]["value"]
        assert v is None or (isinstance(v, (int, float)) and math.isfinite(v)), (key, v)
    assert sorted(values["claims"]) == sorted(CH02_CLAIMS)
    assert sorted(values["checks"]) == sorted(CH02_CHECKS)
    # checks (exact computations) and the exact stitching demo hold at any size, smoke too
    for key in CH02_CHECKS:
        assert values["checks"][key]["holds"], key
    assert values["claims"]["stitching.q_stitches"]["holds"]
    # verdicts.csv lists the claims, then the checks, each thresholded one with its rule
    import pandas as pd

    verdicts = pd.read_csv(out / "verdicts.csv", index_col=0)
    assert list(verdicts["kind"]) == ["claim"] * len(CH02_CLAIMS) + ["check"] * len(CH02_CHECKS)
    for key in ("vi.fixed_point", "successor.sr_exact", "fb.zero_shot", "memory.gru_solves"):
        assert isinstance(verdicts.loc[key, "rule"], str) and len(verdicts.loc[key, "rule"]) > 40, key
    assert values["values"]["stitching.q_learning_steps"]["value"] == 4
    assert values["values"]["successor.sr_error.goal (G)"]["value"] < 1e-9


@pytest.mark.notebook
def test_ch02_tex_tables_are_latex_safe(ch02):
    """Every .tex the notebook writes (offline_continuum has 'λ' and '_' in it) is
    escaped text: ASCII, one cell per column, no raw special character."""
    tables = sorted((ch02[0] / "figures" / "ch02").glob("*.tex"))
    assert len(tables) == 3
    for tex in tables:
        assert latex_problems(tex.read_text()) == [], tex.name


@pytest.mark.notebook
def test_ch02_second_run_is_cached(ch02):
    *_, first_time, second_time = ch02
    results = ch02[0] / "results"
    assert any(results.glob("*/*/result.json"))
    assert second_time < first_time


@pytest.mark.notebook
def test_ch02_executed_notebook_has_parameters_injected(ch02):
    nb = jupytext.read(ch02[1].executed)
    injected = [c for c in nb.cells if "injected-parameters" in c.metadata.get("tags", [])]
    assert injected and 'PRESET = "smoke"' in injected[0].source


@pytest.mark.parametrize("stem", sorted(RG.NOTEBOOKS.values()))
def test_paired_ipynb_matches_the_percent_source(stem):
    py = ROOT / "notebooks" / f"{stem}.py"
    if not py.exists():
        pytest.skip(f"{stem} not written yet")
    ipynb = py.with_suffix(".ipynb")
    assert ipynb.exists(), f"run: jupytext --sync {py}"
    src = [c.source for c in jupytext.read(py).cells]
    paired = [c.source for c in jupytext.read(ipynb).cells]
    assert src == paired, f"{ipynb.name} is out of date: run jupytext --sync notebooks/{py.name}"


@pytest.mark.parametrize("stem", [RG.NOTEBOOKS[c] for c in (2, 3, 4, 5)])
def test_papermill_reads_every_parameter_of_the_parameters_cell(stem, caplog):
    """papermill infers the parameters from the tagged cell; a line it cannot parse (an "="
    in a comment) is a warning on every run and a parameter it reports as unknown."""
    from papermill.translators import PythonTranslator

    [cell] = [c for c in jupytext.read(ROOT / "notebooks" / f"{stem}.py").cells
              if "parameters" in c.metadata.get("tags", [])]
    found = [p.name for p in PythonTranslator.inspect(cell)]
    assert "Unable to parse" not in caplog.text
    common = ["PRESET", "DEVICE", "EXECUTOR", "EXECUTOR_OPTIONS", "OUT_DIR", "RESULTS_DIR", "PROGRESS"]
    assert found == common + (["BUILDINGS"] if stem == RG.NOTEBOOKS[5] else [])


@pytest.mark.notebook
def test_ch05_runs_at_smoke(tmp_path, monkeypatch):
    monkeypatch.delenv("THESISLIB_ENERGYM", raising=False)  # the shipped Energym files, nothing else
    [out] = RG.regenerate(preset="smoke", chapters=[5], executor="local", out=tmp_path / "figures",
                          build=tmp_path / "build", results=tmp_path / "results", progress=False)
    assert out.status == "ok", out.message
    folder = tmp_path / "figures" / "ch05"
    for name in ("emissions_temperature", "load_shifting", "system_id", "daily_reward", "frontier"):
        assert (folder / f"{name}.png").stat().st_size > 1000 and (folder / f"{name}.pdf").exists()
    assert (folder / "agent_decomposition.csv").exists()
    frontier = pd.read_csv(folder / "frontier.csv")
    assert {"Constant (-0.5, +1.0, +0.0)", "RBC, AHU flow 0.5", "PEARL"} <= set(frontier.point), "the sweep, the RBC row"
    assert frontier.on_front.any() and not frontier[frontier.learns].on_front.any()
    values = json.loads((folder / "values.json").read_text())
    for building in ("office_mediterranean", "mixed_use"):  # the smoke preset's buildings, always
        for ctrl in ("RBC", "PEARL", "MPC-DNN"):
            for metric in ("emissions_t", "infraction_days_pct", "latency_s", "reward"):
                v = values["values"][f"{building}.{ctrl}.{metric}"]["value"]
                assert isinstance(v, (int, float)) and math.isfinite(v)
        assert values["values"][f"{building}.RBC.emissions_t"]["value"] > 0
    # the thesis's numbers beside ours are the ones in the reference table (not the literal)
    ref = thesis_reported(chapter=5)
    latency = ref[(ref.artefact == "table:chapter5/results") & (ref.setting == "Mixed-Use")
                  & (ref.method == "PEARL") & (ref.metric == "latency_s_per_action")]["value"]
    assert values["values"]["pearl.latency_s"]["thesis"] == pytest.approx(float(latency.iloc[0]))
    dec = ref[(ref.artefact == "table:chapter5/agent-decomposition") & (ref.method == "PEARL[Probabilistic,MPPI]")]
    assert values["values"]["decomposition.Probabilistic.MPPI"]["thesis"] == pytest.approx(float(dec["value"].iloc[0]))
    for tex in sorted(folder.glob("*.tex")):
        assert latex_problems(tex.read_text()) == [], tex.name
    assert {"office_mediterranean.pearl_emits_less", "office_mediterranean.pearl_comfort",
            "office_mediterranean.pearl_beats_random", "office_mediterranean.pearl_beats_constant",
            "office_mediterranean.pearl_highest_reward", "office_mediterranean.pearl_emits_least_of_learners",
            "system_id.mv_beats_rw", "system_id.mv_beats_untrained", "system_id.mv_beats_no_change",
            "decomposition.mppi_matters_more", "system_id.mv_beats_no_change_one_step",
            "office_mediterranean.pearl_beyond_frontier", "mixed_use.pearl_beyond_frontier",
            "mixed_use.pearl_load_shifts"} <= set(values["claims"])
    assert {"mixed_use.pearl_emits_less", "mixed_use.pearl_comfort"} <= set(values["claims"])
    assert "pearl.latency" not in values["claims"], "latency is a measurement, not a verdict"
    for ctrl in ("Constant", "Random"):  # the sanity baselines are in every results table
        assert math.isfinite(values["values"][f"mixed_use.{ctrl}.reward"]["value"])
    assert values["values"]["system_id.no_change_c"]["value"] > 0
    assert values["values"]["system_id.no_change_one_step_c"]["value"] > 0
    assert values["values"]["mixed_use.RBC, AHU flow 0.5.emissions_t"]["value"] > 0
    for metric in ("comfort_penalty", "high_carbon_share_pct"):
        assert 0 <= values["values"][f"mixed_use.PEARL.{metric}"]["value"]


@pytest.mark.notebook
def test_ch05_building_with_missing_files_is_an_error(tmp_path, monkeypatch):
    """BUILDINGS is a parameter; a building whose files are not in the folder in use stops
    the notebook before any run (it is never left out quietly)."""
    monkeypatch.setenv("THESISLIB_ENERGYM", str(tmp_path))  # an Energym folder without the buildings
    out = RG.run_notebook(5, preset="smoke", out=tmp_path / "figures", build=tmp_path / "build",
                          results=tmp_path / "r", progress=False,
                          extra_parameters={"BUILDINGS": ["office_mediterranean", "mixed_use"]})
    assert out.status == "failed" and "FileNotFoundError" in out.message, out.message
    assert "MixedUse_ahu.idf not found under" in out.message and "$THESISLIB_ENERGYM" in out.message
    assert not (tmp_path / "figures" / "ch05").exists(), "nothing was written"
    assert not (tmp_path / "r").exists() or not any((tmp_path / "r").iterdir()), "no run started"

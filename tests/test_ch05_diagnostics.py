"""benchmarks/bench_sysid_one_step.py and bench_oracle_hparams.py: the Chapter 5 diagnostics,
end to end in the shipped buildings at a toy size, with their measured quantities checked
against what they must be by construction."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fixtures.scripts import benchmark_script


def test_saturation_counts_actions_at_the_bounds():
    ob = benchmark_script("bench_oracle_hparams")
    assert ob.saturation(np.array([[1.0, -1.0], [0.0, 0.995]])) == 0.75


def test_sysid_diagnostic_runs_resumes_and_sees_the_change_model_follow_its_input(tmp_path):
    sd = benchmark_script("bench_sysid_one_step")
    out = tmp_path / "sysid.json"
    argv = ["--preset", "smoke", "--hours", "1", "--seeds", "1", "--out", str(out)]
    assert sd.main(argv) == 0
    saved = json.loads(out.read_text())
    seed = saved["seeds"]["0"]
    assert set(seed["variants"]) == set(sd.VARIANTS)
    for v in seed["variants"].values():
        assert v["one_step_heldout"] > 0 and v["horizon_heldout"] > 0 and v["one_step_train"] > 0
    # a change model adds its prediction to the current value: its next temperature moves
    # one for one with the current one until it has learnt otherwise (a next-state model
    # need not)
    assert seed["variants"]["predict_delta"]["sensitivity"] == pytest.approx(1.0, abs=0.2)
    assert 0 < seed["coverage"]["input_span_share_zone_t"] <= 1
    assert saved["summary"]["no_change"]["no_change_one_step"][0] == pytest.approx(seed["no_change_one_step"])
    # a rerun with the same settings keeps what is there and computes nothing again
    before = out.read_text()
    assert sd.main(argv) == 0
    assert json.loads(out.read_text())["seeds"] == json.loads(before)["seeds"]
    assert sd.main(["--hours", "0", "--out", str(out)]) == 2


def test_oracle_diagnostic_records_every_pass(tmp_path):
    ob = benchmark_script("bench_oracle_hparams")
    out = tmp_path / "oracle.json"
    assert ob.main(["--building", "offices", "--days", "1", "--periods", "1", "--variants", "tuned",
                    "--out", str(out)]) == 0
    r = json.loads(out.read_text())["variants"]["tuned"]
    assert len(r["pretrain_rewards"]) == 1 and len(r["saturated_share_by_pass"]) == 2
    assert r["sac"]["lr"] == pytest.approx(1.5e-3)  # the Offices' tuned column
    assert all(0 <= s <= 1 for s in r["saturated_share_by_pass"])

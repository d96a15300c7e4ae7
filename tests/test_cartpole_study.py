"""The Cartpole study (§8.4): the quick version runs end to end; bad arguments fail clearly."""

import dataclasses
import json
import os

import numpy as np
import pytest

from fitjax.analysis import cartpole_study
from fitjax.analysis.cartpole_study import QUICK, StudyConfig


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("cartpole_study"))
    assert cartpole_study.main(["--out", out, "--quick"]) == 0
    with open(os.path.join(out, "results.json")) as fh:
        return out, json.load(fh)


def test_quick_study_writes_figures_and_json(quick_run):
    out, res = quick_run
    for name in ("fig3a_regret.png", "fig3b_late_learners.png", "results.json"):
        assert os.path.getsize(os.path.join(out, name)) > 1000
    n = QUICK.iterations
    assert len(res["regret"]) == len(res["bound"]) == len(res["f"]) == n
    assert set(res["late_learners"]) == set(res["late_learners_summary"]) == {str(s) for s in QUICK.starts}
    for s, v in res["late_learners"].items():
        assert len(v) == n - int(s) + 1 and all(np.isfinite(v))
    assert res["settings"]["iterations"] == n
    assert all(np.isfinite(res["regret"]))


def test_quick_study_regret_below_theorem1_as_stated(quick_run):
    _, res = quick_run
    assert res["assumption_checks"] and all(res["assumption_checks"].values())
    assert res["assumptions_hold"] and res["regret_below_bound"] and res["bound_holds"]
    assert np.all(np.asarray(res["regret"]) <= np.asarray(res["bound"]))
    assert res["growth_exponent"] < 1.0
    # the online loop's θ_i are exactly projected OGD replayed on the stored data
    assert res["online_vs_offline_ogd_max_abs_diff"] < 1e-5
    # Clipped labels: the measured f_i is at most the bias gap c/√i − c/√N, and 0 at N.
    f, i = np.asarray(res["f"]), np.arange(1, QUICK.iterations + 1)
    gap = QUICK.bias_scale * (1 / np.sqrt(i) - 1 / np.sqrt(QUICK.iterations))
    assert np.all(f <= gap + 1e-5) and f[-1] == pytest.approx(0.0, abs=1e-5)
    assert f[0] > 0.1
    c = res["constants"]
    assert c["D"] == pytest.approx(2 * QUICK.radius)
    assert c["delta"] == pytest.approx(6.0)  # action box [-3, 3]
    # α = λ from the ridge (≤ the measured strong convexity); ridge gradient ≤ λ·radius on K
    assert c["alpha"] == c["ridge"] == QUICK.ridge <= c["alpha_measured"]
    assert c["ridge_grad"] == pytest.approx(QUICK.ridge * QUICK.radius)
    assert c["delta_eff"] == pytest.approx(c["delta"] + c["ridge_grad"] / (2 * c["G"]))
    assert c["max_grad_norm"] <= c["grad_bound"] and c["max_residual"] <= c["delta"]
    assert c["max_theta_norm"] <= QUICK.radius * (1 + 1e-5)


@pytest.mark.parametrize(
    "argv, match",
    [
        (["--quick"], "--out"),
        (["--out", "x", "--iterations", "1"], "iterations must be >= 2"),
        (["--out", "x", "--bias-scale", "-1"], "bias_scale"),
    ],
)
def test_bad_arguments(argv, match, capsys):
    with pytest.raises(SystemExit) as err:
        cartpole_study.main(argv)
    assert err.value.code == 2
    assert match in capsys.readouterr().err


def test_out_must_be_a_folder(tmp_path, capsys):
    path = tmp_path / "file"
    path.write_text("")
    with pytest.raises(SystemExit):
        cartpole_study.main(["--out", str(path), "--quick"])
    assert "not a folder" in capsys.readouterr().err


def test_config_errors():
    with pytest.raises(ValueError, match="start_fractions"):
        StudyConfig(start_fractions=(1.5,))
    with pytest.raises(ValueError, match="ridge"):
        dataclasses.replace(QUICK, ridge=0.0)
    assert StudyConfig(ridge=0.5).alpha == 0.5

"""Table 1's verdicts on cells whose answer is known: each claim must also say no."""

import numpy as np
import pytest

from fitjax.analysis import table1


def _cell(task, algo, learner, seed, finals, iterations=10, version="v"):
    """A finished cell dict (as ``fitjax.study.load_cell`` returns) whose last evaluation gave
    ``finals[who]``: one return per goal."""
    last = {"iteration": iterations}
    for who, returns in finals.items():
        last[f"{who}_episode_returns"] = [float(x) for x in returns]
        last[f"{who}_return"] = float(np.mean(returns))
    return {
        "name": f"{task}-{algo}-{learner}-s{seed}",
        "config": {"env": task, "algo": algo, "learner": {"kind": learner}, "preset": "cpu", "iterations": iterations},
        "seed": seed,
        "summary": {"finished": True, "iterations": iterations},
        "metrics": [{"iteration": i} for i in range(1, iterations)] + [last],
        "regret": None,
        "version": version,
        "algorithm": "3",
        "commit": "abcdef123456",
    }


def _study(learner_over_pets, supervisor_minus_learner=0.0, goals=20, task="reacher", kind="linear", pets=-40.0):
    """FIT (``kind``) and PETS cells, one per seed; seed s's learner scores ``pets * ratio_s``
    on every goal, its supervisor ``supervisor_minus_learner`` above that."""
    rng = np.random.default_rng(0)
    cells = []
    for seed, ratio in enumerate(learner_over_pets):
        noise = rng.normal(0, 0.5, goals)
        p = pets + noise
        learner = p * ratio
        cells.append(
            _cell(task, "fit", kind, seed, {"learner": learner, "supervisor": learner + supervisor_minus_learner})
        )
        cells.append(_cell(task, "pets", None, seed, {"pets": p}))
    return cells


def _claims(cells):
    (row,) = [r for r in table1.table_rows(cells) if r["learner"]]
    return row["claims"]


def test_within_16_percent_holds_fails_and_is_inconclusive():
    assert _claims(_study([0.9, 0.95, 1.0, 0.92, 1.05]))["within"]["verdict"] == "holds"
    assert _claims(_study([1.5, 1.45, 1.6, 1.4, 1.55]))["within"]["verdict"] == "does not hold"
    # seeds on both sides of 1.16: the interval contains it
    assert _claims(_study([1.0, 1.35, 1.05, 1.3, 1.15]))["within"]["verdict"] == "inconclusive"
    # clearly within, but on 3 seeds: no verdict
    few = _claims(_study([0.9, 0.92, 0.91]))["within"]
    assert few["verdict"] == "inconclusive" and few["interval"]["high"] < 1.16


def test_the_learner_beats_its_supervisor_only_when_the_pairs_say_so():
    # 2 points below the supervisor at every seed and goal: does not hold
    assert _claims(_study([1.0] * 5, supervisor_minus_learner=2.0))["beats_supervisor"]["verdict"] == "does not hold"
    assert _claims(_study([1.0] * 5, supervisor_minus_learner=-2.0))["beats_supervisor"]["verdict"] == "holds"


def test_mlp_against_linear_is_paired_per_seed():
    """The mean favours the MLP, but the per-seed differences (the committed Pusher ones and two
    more like them) do not: inconclusive, not holds."""
    linear = [-100.0] * 5
    diffs = [-8.9, -10.6, 39.9, -9.5, -10.1]
    assert np.mean(diffs) > 0
    cells = []
    for seed, (base, d) in enumerate(zip(linear, diffs)):
        goals = np.linspace(-3, 3, 20)
        cells.append(_cell("pusher", "fit", "linear", seed, {"learner": base + goals, "supervisor": base + goals}))
        cells.append(_cell("pusher", "fit", "mlp", seed, {"learner": base + d + goals, "supervisor": base + goals}))
        cells.append(_cell("pusher", "pets", None, seed, {"pets": -60 + goals}))
    rows = table1.table_rows(cells)
    (claim,) = table1.mlp_claims(rows, cells)
    assert claim["estimate"] == pytest.approx(np.mean(diffs)) and claim["verdict"] == "inconclusive"
    better = [_cell("pusher", "fit", "mlp", s, {"learner": np.full(20, -90.0 + s)}) for s in range(5)]
    worse = [_cell("pusher", "fit", "linear", s, {"learner": np.full(20, -100.0)}) for s in range(5)]
    (holds,) = table1.mlp_claims(table1.table_rows(better + worse), better + worse)
    assert holds["verdict"] == "holds" and holds["paper"] == "holds"


def test_columns_use_the_goals_every_cell_shares_and_the_sample_std():
    cells = [
        _cell("reacher", "fit", "linear", 0, {"learner": [-10, -20, -30, -99, -99], "supervisor": [-1, -2, -3]}),
        _cell("reacher", "fit", "linear", 1, {"learner": [-30, -40, -50, -99, -99], "supervisor": [-1, -2, -3]}),
        _cell("reacher", "pets", None, 0, {"pets": [-5, -5, -5]}),
    ]
    (row,) = table1.table_rows(cells)
    learner = row["returns"]["learner"]
    assert row["goals"] == 3 and learner["seed_means"] == [-20.0, -40.0]
    assert learner["mean"] == -30.0 and learner["std"] == pytest.approx(np.std([-20, -40], ddof=1))
    assert row["claims"]["within"]["seeds"] == [0]  # the seed both FIT and PETS have


def test_aggregate_is_one_at_pets_level_and_zero_doing_nothing():
    cells = _study([1.0] * 5, task="reacher") + _study([1.0] * 5, task="pusher", pets=-60.0)
    rows = table1.table_rows(cells)
    (agg,) = table1.normalised_aggregate(rows, {"reacher": -180.0, "pusher": -150.0})
    assert agg["tasks"] == ["reacher", "pusher"] and agg["mean"]["estimate"] == pytest.approx(1.0, abs=1e-6)
    nothing = _study([4.5] * 5, task="reacher")  # -40 * 4.5 = -180: the zero action's return
    (agg,) = table1.normalised_aggregate(table1.table_rows(nothing), {"reacher": -180.0})
    assert agg["mean"]["estimate"] == pytest.approx(0.0, abs=0.05)


def test_regret_rows_say_linear_for_an_offset_line_and_sublinear_for_sqrt():
    n = list(range(1, 101))
    cells = []
    for seed in range(3):
        line = _cell("pusher", "fit", "linear", seed, {"learner": [-1.0]})
        line["regret"] = {"n": n, "regret": [20 + 0.15 * k + 0.01 * seed for k in n]}
        curve = _cell("pusher", "fit", "mlp", seed, {"learner": [-1.0]})
        curve["regret"] = {"n": n, "regret": [5 * np.sqrt(k) + seed for k in n]}
        cells += [line, curve]
    by_kind = {r["learner"]: r for r in table1.regret_rows(cells)}
    assert by_kind["linear"]["growth"]["verdict"] == "linear" and by_kind["linear"]["per_seed"] == ["linear"] * 3
    assert by_kind["mlp"]["growth"]["verdict"] == "sublinear"
    text = table1.render_table(table1.table_rows(cells), cells)
    assert "**linear**" in text and "**sublinear**" in text

"""The paper's evaluation (morphik.bench): Table III / II on packed robots, Table V by calling the stages."""
import numpy as np
import pytest
import torch

from morphik import bench as ev
from morphik.learn.model import ModelConfig, MorphIK


@pytest.fixture(scope="module")
def net():
    torch.manual_seed(0)
    m = MorphIK(ModelConfig.tiny())
    with torch.no_grad():
        for p in m.parameters():
            p.add_(0.05 * torch.randn_like(p))
    return m.eval()


def test_table3_dls_columns_and_random_rows(net):
    """Table III: one row per target, 3 DLS steps lower the mean error of both seed kinds by 20% or more, and the
    random rows are the same DLS on uniform seeds (reproducible from the generator)."""
    held = ev.heldout_set(2)
    r = ev.table3(net, held, 3, np.random.default_rng(0), columns=(0, 3), progress=False)
    assert r.pos_pct.shape == r.rand_pos_pct.shape == (len(held) * 3, 2)
    for P in (r.pos_pct, r.rand_pos_pct):
        assert P[:, 1].mean() < 0.8 * P[:, 0].mean()
    again = ev.table3(net, held, 3, np.random.default_rng(0), columns=(0, 3), progress=False)
    assert np.array_equal(again.rand_pos_pct, r.rand_pos_pct) and np.array_equal(again.pos_pct, r.pos_pct)
    assert [g[0] for g in r.groups()] == ["Heldout 6-DoF", "Heldout 7-DoF", "Heldout 8-DoF", "Heldout 9-DoF",
                                          "Heldout, all"]


def test_table2_counts_are_consistent(net):
    """Table II: distinct solutions never outnumber in-spec ones, which never outnumber the samples."""
    r = ev.table2(net, ev.heldout_set(1), 2, np.random.default_rng(1), samples=16, progress=False)
    assert r.in_spec.shape == (8,) and np.all(r.distinct <= r.in_spec) and np.all(r.in_spec <= 16)
    assert np.all(np.isnan(r.std) == (r.in_spec < 2))


def test_timing_calls_the_stages_and_leaves_the_solver_alone(net):
    """Table V times `seed_source`, `polish_canonical` and `solve` as they are: nothing on the solver is replaced."""
    from morphik.robots import real as robots
    from morphik.solve.solver import Solver, SolverOptions

    e = robots.get("ur5")
    s = Solver(e.pinocchio_model(), e.tip, base=e.base, checkpoint=net,
               options=SolverOptions(**ev.PIPELINE_OPTIONS))
    before = dict(vars(s))
    rows = ev.timing(s, batches=(1, 4), samples=4, repeats=lambda b: 2)
    assert [r["poses"] for r in rows] == [1, 4]
    for r in rows:
        assert r["model_ms"] > 0 and r["dls_ms"] > 0 and r["select_ms"] >= 0
        assert r["total_ms"] >= r["model_ms"] * 0.5 and r["total_per_pose_ms"] == pytest.approx(r["total_ms"] / r["poses"])
    assert vars(s).keys() == before.keys() and all(vars(s)[k] is v for k, v in before.items())
    assert "| 4 |" in ev.timing_markdown(rows, "test CPU")

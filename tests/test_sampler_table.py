"""`morphik sampler-table --sweep bound`: the distinct-solution ceiling of a pose, on real arms."""
import numpy as np

from morphik.robots import real as robots
from morphik.bench.sampler_table import distinct_bound


def test_distinct_bound_covers_6_and_7_dof_arms_and_is_a_ceiling(tmp_path):
    """Only 6/7-DoF arms get a row; on the Kinova Jaco2 (a handful of IK branches within its limits) 1024
    polished uniform seeds find at least as many distinct solutions as one 128-sample model call."""
    path = tmp_path / "m.json"
    robots.write_manifest(path, dofs=(6, 9), distinct=True)
    import json

    rows = [r for r in json.loads(path.read_text()) if r["name"] in ("kinova_jaco2_j2s6s200", "talos_torso_left_arm")]
    path.write_text(json.dumps(rows))
    table = distinct_bound(str(path), n=1024, steps=40, targets=2).splitlines()
    body = [line.split("|")[1:-1] for line in table[2:]]
    assert [c[0].strip() for c in body] == ["kinova_jaco2_j2s6s200"]
    name, dof, in_spec, mean_bound, max_bound, model = (c.strip() for c in body[0])
    assert dof == "6" and int(in_spec.split("/")[0]) > 100
    assert 2 <= float(mean_bound) <= 16 and float(model) <= float(mean_bound) and int(max_bound) >= float(mean_bound)
    assert np.isfinite(float(model))


def test_symmetry_sweep_keeps_in_spec_and_spreads_panda(tmp_path):
    """`--sweep symmetry` on panda (a spherical shoulder): with the same draws the symmetry maps leave the
    in-spec count unchanged (exact maps) and do not lower the distinct count of model seeds."""
    import json

    from morphik.bench.sampler_table import symmetry_sweep

    path = tmp_path / "m.json"
    robots.write_manifest(path, dofs=(7, 7), distinct=True)
    rows = [r for r in json.loads(path.read_text()) if r["name"] == "panda"]
    path.write_text(json.dumps(rows))
    body = [[c.strip() for c in line.split("|")[1:-1]] for line in symmetry_sweep(str(path), targets=16).splitlines()[2:]]
    got = {(r[0], r[1]): r for r in body}
    assert set(got) == {("model", "False"), ("model", "True"), ("uniform", "False"), ("uniform", "True")}
    for k in ("model", "uniform"):
        assert got[(k, "False")][2] == got[(k, "True")][2]
        assert got[(k, "False")][3] == "nan"
    assert float(got[("model", "True")][4]) >= float(got[("model", "False")][4])

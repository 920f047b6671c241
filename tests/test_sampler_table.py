"""`morphik sampler-table --sweep bound`: the distinct-solution ceiling of a pose, on real arms."""
import numpy as np

from morphik import robots
from morphik.sampler_table import distinct_bound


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

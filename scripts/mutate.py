"""Faults on purpose: apply small faults, one at a time, to a throwaway copy of the tree, build it, run the tests,
and report which faults the tests caught and by which test.

Run on demand, not in CI: it builds the copy once and then once per C++ fault (one job, incremental), and runs
the test subset once per fault (about an hour on 2 cores for the whole list):

    python scripts/mutate.py                                # every fault; writes results/mutation.md
    python scripts/mutate.py --faults dls_half,damping_x4 --tests tests/test_dls_oracle.py --no-write
    python scripts/mutate.py --list

The copy is `git archive <rev>` (default HEAD: commit what you want judged) unpacked into a temporary folder.
It is installed with `pip install --no-deps --no-build-isolation .` into a venv made with
`python -m venv --system-site-packages` (torch, Pinocchio and the build tools are reused; a `sitecustomize`
there drops any editable morphik of the outer environment from the import path), so nothing is installed into
the Python that runs this script. The build folder of the copy makes each C++ fault an incremental build; a
Python fault is copied over the installed module. The clean copy's run of the same tests is the baseline: a
test counts as catching a fault only if it passed there.

Each fault names the tests written for its behaviour (`expect`): a fault is "caught" when any test fails, and
caught "as designed" when one of those does; caught by other tests only is "by accident".
"""
from __future__ import annotations

import argparse
import datetime
import os
import shutil
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Fault:
    """One small fault: replace `old` (found exactly once) by `new` in `path`."""

    name: str
    area: str
    path: str
    old: str
    new: str
    what: str
    expect: tuple  # test id prefixes written for this fault's behaviour

    @property
    def cpp(self) -> bool:
        return self.path.startswith("cpp/")


FAULTS = [
    # the five of issue 20 ------------------------------------------------------------------------------
    Fault("dls_half", "DLS", "cpp/src/dls.cpp",
          "std::max(lower[i], q[i] + dq[i])", "std::max(lower[i], q[i] + 0.5 * dq[i])",
          "the DLS update scaled by 0.5",
          ("tests/test_dls_oracle.py::", "tests/test_core.py::test_dls_lowers_error_each_step_and_converges")),
    Fault("canonical_no_flip", "canonical form", "cpp/src/canonical.cpp",
          "if (wc(k) < 0) {", "if (false && wc(k) < 0) {",
          "the canonical flip of an axis to a positive first component skipped",
          ("tests/test_canonical_invariance.py::", "tests/test_core.py::test_canonical_invariant_under_axis_flips")),
    Fault("flip_slack_0.02", "symmetry maps", "cpp/src/symmetry.cpp",
          "const bool fits = a[0] <= upper[i] && a[1] <= upper[i + 1] && a[2] <= upper[i + 2];",
          "const bool fits = a[0] <= upper[i] + 0.02 && a[1] <= upper[i + 1] + 0.02 && a[2] <= upper[i + 2] + 0.02;",
          "a spherical-wrist flip allowed 0.02 rad past a limit",
          ("tests/test_sample_oracle.py::test_spread_keeps_every_boundary_seed_inside_the_limits_exactly",
           "tests/test_sample_oracle.py::test_sample_at_the_map_boundaries_is_judged_exact_by_pinocchio")),
    Fault("flip_slack_1e-3", "symmetry maps", "cpp/src/symmetry.cpp",
          "const bool fits = a[0] <= upper[i] && a[1] <= upper[i + 1] && a[2] <= upper[i + 2];",
          "const bool fits = a[0] <= upper[i] + 1e-3 && a[1] <= upper[i + 1] + 1e-3 && a[2] <= upper[i + 2] + 1e-3;",
          "the same flip allowed 1e-3 rad past a limit",
          ("tests/test_sample_oracle.py::test_spread_keeps_every_boundary_seed_inside_the_limits_exactly",
           "tests/test_sample_oracle.py::test_sample_at_the_map_boundaries_is_judged_exact_by_pinocchio")),
    Fault("damping_x4", "DLS", "cpp/src/dls.cpp",
          "gram(Jbuf, n, lam2 * scale + 1e-18, A);", "gram(Jbuf, n, 4.0 * lam2 * scale + 1e-18, A);",
          "the DLS damping times 4",
          ("tests/test_dls_oracle.py::",)),
    Fault("int8_batch_float32", "forward pass", "cpp/src/onestep_kernels.cpp",
          "  if (m.q && x.cols() % 4 == 0 && n_out % 8 == 0) return linear_int8(",
          "  if (m.q && x.rows() <= kHalfRows && x.cols() % 4 == 0 && n_out % 8 == 0) return linear_int8(",
          "on AVX2 a batch of more than 8 rows reads float32 weights (0.14's rule): a target's seeds depend on its call's size",
          ("tests/test_fastpath.py::test_int8_seeds_do_not_depend_on_the_batch_beside_them",)),
    Fault("network_view_ignored_cpp", "forward pass", "cpp/src/solver.cpp",
          "const Chain view = network_view(m.canon);", "const Chain view = m.canon;",
          "the C++ Solver gives the network a UR arm's +-2 pi ranges as they are (beyond its training ranges)",
          ("tests/test_network_view.py::test_cpp_and_python_seeds_read_the_same_view",)),
    Fault("network_view_ignored_python", "forward pass", "python/morphik/solve/solver.py",
          "self._net_chain = network_view(self.canonical.chain)", "self._net_chain = self.canonical.chain",
          "the Python Solver gives the network (torch path, fine-tuning) ranges of more than a turn as they are",
          ("tests/test_network_view.py::test_ranges_over_a_turn_are_capped_around_their_middle",)),
    Fault("network_view_ignored_model_seeds", "forward pass", "python/morphik/solve/seeds.py",
          "        if view:\n            chain = network_view(chain)\n", "",
          "ModelSeeds gives the network the limits as they are when its caller passes the chain itself",
          ("tests/test_network_view.py::test_the_view_makes_the_prior_better_on_plus_minus_two_pi_joints",
           "tests/test_network_view.py::test_cpp_and_python_seeds_read_the_same_view")),
    Fault("cholesky_diagonal_unreduced", "DLS", "cpp/src/dls.cpp",
          "for (int k = 0; k < j; ++k) d -= A[j][k] * A[j][k];", "for (int k = 0; k < j; ++k) d -= 0.0 * A[j][k];",
          "the DLS step's 6 x 6 Cholesky leaves each pivot unreduced: the step solves another system",
          ("tests/test_dls_oracle.py::",)),
    # kinematics, canonical form, pipeline selection, forward pass, q maps ----------------------------------
    Fault("error_in_tool_frame", "kinematics", "cpp/src/kinematics.cpp",
          "e.tail<3>() = current.R * w;",
          "e.tail<3>() = w;",
          "the DLS orientation error left in the tool frame, not the base frame",
          ("tests/test_dls_oracle.py::",)),
    Fault("scale_without_tool", "canonical form", "cpp/src/canonical.cpp",
          "return L + (tool - c.back()).norm();", "return L;",
          "the canonical scale from the axis points alone, without the tool segment",
          ("tests/test_zoo.py::test_unit_length_and_canonical", "tests/test_core.py::test_canonical_is_idempotent")),
    Fault("least_accurate_pick", "pipeline selection", "cpp/src/pipeline.cpp",
          "stable_order(order.data(), S, [&](int s) { return ok[s] ? score[s] : score[s] + 1e12; });",
          "stable_order(order.data(), S, [&](int s) { return ok[s] ? -score[s] : score[s] + 1e12; });",
          "the fused pipeline selects the least accurate in-spec candidate",
          ("tests/test_pipeline.py::test_fused_stages_match_the_python_stages",)),
    Fault("veto_ignored_in_stages", "pipeline selection", "cpp/src/pipeline.cpp",
          "ok[s] = in_spec(opt, ep[s], eo[s]) && opt.admissible(theta + s * c.n);",
          "ok[s] = in_spec(opt, ep[s], eo[s]);",
          "the stages ignore the veto (a geometry model's collision check): colliding candidates count as solved",
          ("tests/test_solver.py::test_collision_veto_sends_colliding_answers_to_the_rescue",
           "tests/test_solver.py::test_admissible_veto_in_the_core_call")),
    Fault("vetoed_rank_first", "pipeline selection", "cpp/src/pipeline.cpp",
          "double rank(int s) const { return score[s] + (!ok[s] && in_spec(opt, ep[s], eo[s]) ? kVetoed : 0.0); }",
          "double rank(int s) const { return score[s]; }",
          "vetoed candidates rank by their score alone: restarts never replace an exact colliding answer",
          ("tests/test_solver.py::test_collision_veto_sends_colliding_answers_to_the_rescue",)),
    Fault("lazy_takes_inexact", "pipeline selection", "cpp/src/pipeline.cpp",
          "if (!exact(e_p, e_o) || !accepted(start.data(), e_p, e_o)) return false;",
          "if (!accepted(start.data(), e_p, e_o)) return false;",
          "the lazy polish settles on its first in-spec candidate whether or not the final polish made it exact",
          ("tests/test_solver.py::test_lazy_polish_converges_where_every_seed_polished_does_and_leaves_seeds_unpolished",)),
    Fault("lazy_ignored", "pipeline selection", "cpp/src/solver.cpp",
          "  p.lazy = o.lazy_polish;\n", "  p.lazy = false;\n",
          "SolverOptions.lazy_polish never reaches the pipeline: every seed is polished",
          ("tests/test_solver.py::test_lazy_polish_converges_where_every_seed_polished_does_and_leaves_seeds_unpolished",)),
    Fault("exact_mask_ignored", "training", "python/morphik/learn/distill.py",
          "        mse = mse * exact.to(mse.dtype)\n", "        mse = mse * 1.0\n",
          "teacher_exact computes the spec mask but regresses every polished endpoint anyway",
          ("tests/test_distill.py::test_exact_teacher_targets_mask_the_distillation_to_endpoints_in_spec",)),
    Fault("exact_spec_position_only", "training", "python/morphik/learn/distill.py",
          "    spec = (ep[:, -1] < EXACT_POSITION) & (eo[:, -1] < EXACT_ORIENTATION)\n",
          "    spec = ep[:, -1] < EXACT_POSITION\n",
          "the exact-target mask ignores orientation: endpoints with the right position and a wrong rotation count",
          ("tests/test_distill.py::test_exact_teacher_targets_mask_the_distillation_to_endpoints_in_spec",)),
    Fault("self_polish_steps_dropped", "training", "python/morphik/learn/distill.py",
          "        x_p = polish_targets(chains, targets, x_s.detach(), cfg.self_polish)\n",
          "        x_p = polish_targets(chains, targets, x_s.detach(), 0)\n",
          "the student's own outputs become their targets unpolished: the self term is zero and teaches nothing",
          ("tests/test_distill.py::test_self_polish_regresses_each_draw_onto_its_own_polished_output",)),
    Fault("interleave_rows_swapped", "forward pass", "cpp/src/onestep.cpp",
          "src[(group * g + r) * out + j]", "src[(group * g + (r ^ 1)) * out + j]",
          "the interleaved int8 copies (pairs for the one-row AVX2 kernel, quads for the VNNI one) swap their input "
          "rows two by two",
          ("tests/test_forward_int8.py::test_int8_seeds_are_as_accurate_as_the_stored_weights",
           "tests/test_fastpath.py::test_int8_kernels_match_their_numpy_reference")),
    Fault("vnni_rows_first_scale", "forward pass", "cpp/src/onestep_kernels.cpp",
          "const __m512 vsx = _mm512_set1_ps(sx[r]);", "const __m512 vsx = _mm512_set1_ps(sx[0]);",
          "the AVX-512 VNNI kernel scales every row's sums by the first row's input scale (needs a VNNI CPU)",
          ("tests/test_fastpath.py::test_int8_kernels_match_their_numpy_reference",)),
    Fault("vnni_blocks_swapped", "forward pass", "cpp/src/onestep_kernels.cpp",
          "_mm512_loadu_si512((const void*)(p + 64 * k))",
          "_mm512_loadu_si512((const void*)(p + 64 * (JB - 1 - k)))",
          "the AVX-512 VNNI kernel reads its output blocks' weights in reverse order (needs a VNNI CPU)",
          ("tests/test_fastpath.py::test_int8_kernels_match_their_numpy_reference",)),
    Fault("vnni_unsigned_offset_kept", "forward pass", "cpp/src/onestep_kernels.cpp",
          "_mm512_set1_epi32(128 * xsum[r])", "_mm512_set1_epi32(127 * xsum[r])",
          "the AVX-512 VNNI kernel takes the weights' +128 offset out as +127 (needs a VNNI CPU)",
          ("tests/test_fastpath.py::test_int8_kernels_match_their_numpy_reference",)),
    Fault("vnni_row_tail_dropped", "forward pass", "cpp/src/onestep_kernels.cpp",
          "    linear_int8x_vnni<1, 1>(xq, xsum, sx, in, q4, scale, b, n_out, o, j64, n_out);\n", "",
          "the one-row AVX-512 VNNI kernel leaves the outputs past its last block of 64 unwritten (the shipped "
          "widths are all multiples of 64; needs a VNNI CPU)",
          ("tests/test_fastpath.py::test_int8_kernels_of_odd_widths_follow_the_avx2_rule",)),
    Fault("lazy_restart_unsettled", "pipeline rescue", "cpp/src/pipeline.cpp",
          "if (start_ok[j] && lazy(opt) && opt.final_steps > 0 &&\n            settles(starts.data() + j * n, start_ep[j], start_eo[j])) {",
          "if (start_ok[j] && lazy(opt)) {",
          "a lazy round of restarts stops at its first start in spec, polished to machine precision or not",
          ("tests/test_solver.py::test_lazy_polish_converges_where_every_seed_polished_does_and_leaves_seeds_unpolished",
           "tests/test_solver.py::test_lazy_restarts_stop_at_the_first_exact_start_and_converge_where_every_start_polished_does")),
    Fault("restarts_all_lazy", "pipeline rescue", "cpp/src/pipeline.cpp",
          "if (start_ok[j] && lazy(opt) && opt.final_steps > 0 &&", "if (false && start_ok[j] && lazy(opt) && opt.final_steps > 0 &&",
          "the restarts' rounds never stop early (every start polished, lazily or not)",
          ("tests/test_solver.py::test_lazy_restarts_stop_at_the_first_exact_start_and_converge_where_every_start_polished_does",)),
    Fault("ckpt_cadence_late", "checkpoints", "python/morphik/learn/training/loop.py",
          "            self.last_ckpt = wall\n", "            self.last_ckpt = wall + 1.0\n",
          "each state write comes a second later than its interval: a kill loses more than the cadence promises",
          ("tests/test_faults.py::test_save_cadence_writes_on_time_and_exports_on_stop",)),
    Fault("nearest_is_farthest", "pipeline selection", "cpp/src/solver.cpp",
          "if (pick < 0 || dist < best) {", "if (pick < 0 || dist > best) {",
          "closest_to picks the farthest converged candidate",
          ("tests/test_solver.py::test_closest_to_returns_nearest_converged_candidate",)),
    Fault("attention_scale", "forward pass", "cpp/src/onestep_kernels.cpp",
          "const float scale = 1.0f / std::sqrt((float)dh);", "const float scale = 1.0f / (float)dh;",
          "the compiled forward pass scales attention by 1/dh, not 1/sqrt(dh)",
          ("tests/test_fastpath.py::test_cpp_numpy_and_torch_agree", "tests/test_fastpath.py::test_tiny_preset_agrees")),
    Fault("flip_middle_sign", "q maps", "cpp/src/symmetry.cpp",
          "lowest_turn(flips[f].mirror - t[i + 1], lower[i + 1])", "lowest_turn(t[i + 1] - flips[f].mirror, lower[i + 1])",
          "the flip maps the middle angle b to b - mirror, not mirror - b",
          ("tests/test_sample_oracle.py::test_sample_at_the_map_boundaries_is_judged_exact_by_pinocchio",
           "tests/test_sample_oracle.py::test_spread_keeps_every_boundary_seed_inside_the_limits_exactly")),
    Fault("flip_mirror_halved", "q maps", "cpp/src/symmetry.cpp",
          "out.push_back(Flip{i, 2.0 * std::atan2(", "out.push_back(Flip{i, 1.0 * std::atan2(",
          "a triple's mirror is the middle angle that aligns its outer axes, not twice it",
          ("tests/test_symmetry.py::test_flip_triples_are_found_and_keep_the_pose",)),
    Fault("turn_slack_1e-9", "q maps", "cpp/src/symmetry.cpp",
          "if (y >= lo && y <= hi) t[j] = y;", "if (y >= lo - 1e-9 && y <= hi + 1e-9) t[j] = y;",
          "a whole turn accepted up to 1e-9 rad past a limit",
          ("tests/test_sample_oracle.py::test_spread_keeps_every_boundary_seed_inside_the_limits_exactly",)),
    Fault("continuous_sin_cos", "q maps", "python/morphik/robot/pinocchio.py",
          "out[:, iq_con] = np.cos(q[:, con])\n            out[:, iq_con + 1] = np.sin(q[:, con])",
          "out[:, iq_con] = np.sin(q[:, con])\n            out[:, iq_con + 1] = np.cos(q[:, con])",
          "continuous joints written into Pinocchio's q as (sin, cos)",
          ("tests/test_pinocchio_oracle.py::test_q_mappings_round_trip",
           "tests/test_pinocchio_oracle.py::test_zero_is_the_robots_joint_zero")),
    # tracking, the fine-tune cache, faults during fine-tuning and checkpointing -----------------------------
    Fault("q_init_no_shortcut", "tracking", "cpp/src/solver.cpp",
          "    if (all) {\n      out.shortcut = true;", "    if (false) {\n      out.shortcut = true;",
          "solve() never returns q_init (as given or polished): it only joins the candidates",
          ("tests/test_tracking.py::", "tests/test_solver.py::test_q_init_that_solves_comes_back_unchanged")),
    Fault("fingerprint_2_decimals", "fine-tune cache", "python/morphik/robot/chain.py",
          "FINGERPRINT_DECIMALS = 6", "FINGERPRINT_DECIMALS = 2",
          "the cache key rounds canonical parameters to 2 decimals",
          ("tests/test_finetune_cache.py::",)),
    Fault("ctrl_c_not_deferred", "fine-tuning", "python/morphik/learn/finetune.py",
          "interrupted = _DeferredInterrupt()",
          'interrupted = type("NoDefer", (), {"flag": False, "restore": lambda self: None})()',
          "fine-tuning takes Ctrl-C wherever it lands (inside the EMA update too)",
          ("tests/test_faults.py::test_ctrl_c_inside_the_ema_update_keeps_the_last_finished_step",)),
    Fault("active_set_not_passed", "DLS", "cpp/src/solver.cpp",
          "  p.dls.active_set = o.active_set;\n", "",
          "SolverOptions.active_set never reaches the C++ pipeline: its seed stage takes the plain clamped step",
          ("tests/test_cpp_solver.py::test_cpp_seed_stage_is_the_python_polish_with_and_without_the_active_set",)),
    Fault("active_set_frees_inward", "DLS", "cpp/src/dls.cpp",
          "((q[i] <= lower[i] && dq[i] < 0.0) || (q[i] >= upper[i] && dq[i] > 0.0))",
          "((q[i] <= lower[i] && dq[i] > 0.0) || (q[i] >= upper[i] && dq[i] < 0.0))",
          "the active set freezes a joint at its limit that the step moves back inside, and clamps the outward one",
          ("tests/test_dls_oracle.py::test_one_active_set_step_equals_the_oracle",
           "tests/test_dls_oracle.py::test_active_set_converges_where_a_joint_sits_at_its_limit")),
    Fault("best_effort_uncapped", "pipeline", "cpp/include/morphik/pipeline.hpp",
          "return (!in_spec && score > 10.0 && final_steps > 5) ? 5 : final_steps;", "return final_steps;",
          "a best effort far from spec takes every final step again (an unreachable batch 6-7x a reachable one)",
          ("tests/test_new_user.py::test_a_best_effort_far_from_spec_takes_at_most_five_final_steps",)),
    Fault("anchor_weights_ignored", "fine-tuning", "python/morphik/learn/finetune.py",
          "    cfg = anchor_config(anchor)\n", "    cfg = anchor_config(None)\n",
          "Solver.finetune(anchor=...) silently fine-tunes with the default weights",
          ("tests/test_finetune.py::test_anchor_weights_reach_the_one_step_objective",
           "tests/test_orientation_diagnosis.py::test_finetune_weights_measures_each_variant_on_the_same_targets")),
    Fault("straight_share_ignored", "generator", "python/morphik/robots/zoo.py",
          "    straight = U[:, _U_STRAIGHT] < share\n", "    straight = U[:, _U_STRAIGHT] < 0.0\n",
          "the zoo draws no straight robot whatever straight_share says (training would silently use the default zoo)",
          ("tests/test_zoo.py::test_straight_robots_stretch_along_the_first_axis",
           "tests/test_zoo.py::test_straight_share_draws_that_share_and_leaves_the_others")),
    Fault("straight_share_held_out", "training", "python/morphik/learn/distill.py",
          '        eval_pool = lambda: load_zoo(split="heldout", dofs=cfg.dofs, **zoo_kw)  # noqa: E731\n',
          '        eval_pool = lambda: load_zoo(split="heldout", dofs=cfg.dofs, straight_share=cfg.straight_share,  # noqa: E731\n'
          '                                     **zoo_kw)\n',
          "a run with straight robots evaluates on another held-out set, so its curve no longer compares with others",
          ("tests/test_distill.py::test_straight_share_reaches_the_training_robots_only",)),
    Fault("write_in_place", "checkpoints", "python/morphik/_files.py",
          "        write(tmp)\n        os.chmod(tmp, mode)\n        os.replace(tmp, path)\n",
          "        write(str(path))\n        os.chmod(path, mode)\n",
          "checkpoints written in place, not through a temporary file and a rename",
          ("tests/test_faults.py::test_a_kill_inside_the_checkpoint_write_leaves_the_previous_checkpoint",
           "tests/test_faults.py::test_a_writer_killed_at_random_moments_never_leaves_a_torn_file")),
]

DEFAULT_TESTS = ["tests/test_dls_oracle.py", "tests/test_sample_oracle.py", "tests/test_core.py",
                 "tests/test_kinematics.py", "tests/test_symmetry.py", "tests/test_pinocchio_oracle.py",
                 "tests/test_canonical_invariance.py", "tests/test_pipeline.py", "tests/test_solver.py",
                 "tests/test_fastpath.py", "tests/test_tracking.py", "tests/test_finetune_cache.py",
                 "tests/test_finetune.py", "tests/test_faults.py", "tests/test_zoo.py", "tests/test_poses.py"]
"""The subset run per fault: every test of the kernels, the maps, the solver, tracking, the cache and the faults
(not the CLI, viewer, README, training-quality and distillation tests, which judge none of these faults)."""

def default_selection(faults) -> list:
    """`DEFAULT_TESTS` and the files of the tests written for each of `faults` that it lacks (a fault whose test
    is not run cannot be caught as designed)."""
    extra = sorted({e.split("::")[0] for f in faults for e in f.expect} - set(DEFAULT_TESTS))
    return DEFAULT_TESTS + extra


SITECUSTOMIZE = '''"""mutate.py's venv: drop editable morphik installs of the outer environment from the import path."""
import sys

sys.meta_path[:] = [f for f in sys.meta_path
                    if "morphik" not in getattr(f, "known_source_files", {}) and
                    "morphik" not in getattr(f, "known_packages", ())]
'''


def log(msg: str) -> None:
    print(f"[mutate {time.strftime('%H:%M:%S')}] {msg}", flush=True)


def run(cmd, cwd, env, timeout=None, quiet=True) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, cwd=cwd, env=env, timeout=timeout, text=True,
                          capture_output=quiet)


class Copy:
    """The throwaway tree and venv under `work`."""

    def __init__(self, work: Path, rev: str):
        self.work, self.rev = work, rev
        self.tree, self.venv = work / "tree", work / "venv"
        self.python = self.venv / "bin" / "python"
        self.env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
        self.env.update(OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", CMAKE_BUILD_PARALLEL_LEVEL="1",
                        PATH=f"{self.venv / 'bin'}{os.pathsep}{os.environ.get('PATH', '')}")
        self.site: Path = Path()

    def make(self) -> None:
        self.tree.mkdir(parents=True)
        archive = subprocess.run(["git", "archive", "--format=tar", self.rev], cwd=ROOT, capture_output=True,
                                 check=True).stdout
        subprocess.run(["tar", "-x", "-C", str(self.tree)], input=archive, check=True)
        subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", str(self.venv)], check=True)
        self.site = Path(subprocess.run([str(self.python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                                        capture_output=True, text=True, check=True).stdout.strip())
        (self.site / "sitecustomize.py").write_text(SITECUSTOMIZE)

    def build(self) -> tuple[bool, str]:
        t0 = time.time()
        r = run([str(self.python), "-m", "pip", "install", "--no-deps", "--no-build-isolation", "-q", "."],
                self.tree, self.env)
        if r.returncode != 0:
            return False, (r.stdout + r.stderr)[-3000:]
        where = run([str(self.python), "-c", "import morphik, morphik._core as c; print(morphik.__file__); print(c.__file__)"],
                    self.tree, self.env)
        files = where.stdout.split()
        if where.returncode != 0 or not all(f.startswith(str(self.site)) for f in files):
            raise RuntimeError(f"the venv does not import its own morphik: {where.stdout}{where.stderr}")
        log(f"built in {time.time() - t0:.0f} s")
        return True, ""

    def installed(self, path: str) -> Path:
        """The installed file of a source file python/morphik/<x>."""
        return self.site / "morphik" / Path(path).relative_to("python/morphik")

    def tests(self, selection: list, tag: str, timeout: float) -> tuple[set, set, float, str]:
        """(failed test ids, passed test ids, seconds, note) of pytest on `selection` in the copy."""
        xml = self.work / f"{tag}.xml"
        t0 = time.time()
        try:
            r = run([str(self.python), "-m", "pytest", "-p", "no:cacheprovider", "-q", f"--junitxml={xml}",
                     *selection], self.tree, self.env, timeout=timeout)
            note = "" if r.returncode in (0, 1) else f"pytest exit {r.returncode}: {(r.stdout + r.stderr)[-400:]}"
        except subprocess.TimeoutExpired:
            return {"(timeout)"}, set(), time.time() - t0, f"timed out after {timeout:.0f} s"
        failed, passed = set(), set()
        if xml.exists():
            for case in ET.parse(xml).getroot().iter("testcase"):
                cls = case.get("classname", "")
                node = cls.replace(".", "/") + ".py::" + case.get("name", "")
                bad = any(child.tag in ("failure", "error") for child in case)
                skipped = any(child.tag == "skipped" for child in case)
                (failed if bad else passed if not skipped else set()).add(node)
        elif not note:
            note = "no report"
        return failed, passed, time.time() - t0, note


def check(f: Fault, text: str) -> None:
    """ValueError unless the text `f` replaces occurs exactly once in `text` (the file's source)."""
    if text.count(f.old) != 1:
        raise ValueError(f"fault {f.name}: the text to replace occurs {text.count(f.old)} times in {f.path} "
                         f"(the source changed: update the fault)")


def apply(copy: Copy, f: Fault) -> str:
    """Applies `f` to the copy; returns the original text of the file."""
    src = copy.tree / f.path
    text = src.read_text()
    check(f, text)
    src.write_text(text.replace(f.old, f.new))
    if not f.cpp:
        shutil.copyfile(src, copy.installed(f.path))
    return text


def revert(copy: Copy, f: Fault, text: str) -> None:
    src = copy.tree / f.path
    src.write_text(text)
    if not f.cpp:
        shutil.copyfile(src, copy.installed(f.path))


def short(ids: set, n: int = 4) -> str:
    names = sorted(i.split("/")[-1] for i in ids)
    more = f" and {len(names) - n} more" if len(names) > n else ""
    return ", ".join(f"`{x}`" for x in names[:n]) + more


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--faults", default="", help="comma-separated fault names (default: all; see --list)")
    ap.add_argument("--tests", nargs="*", default=None, help=f"test files or ids to run per fault (default: {len(DEFAULT_TESTS)} files; 'all': tests/)")
    ap.add_argument("--rev", default="HEAD", help="the git revision copied (default HEAD)")
    ap.add_argument("--workdir", default=None, help="where the copy and venv go (default: a new temporary folder)")
    ap.add_argument("--keep", action="store_true", help="keep the copy and venv afterwards")
    ap.add_argument("--timeout", type=float, default=1800, help="seconds per test run")
    ap.add_argument("--out", default=str(ROOT / "results" / "mutation.md"), help="the report (markdown)")
    ap.add_argument("--no-write", action="store_true", help="print the table only")
    ap.add_argument("--list", action="store_true", help="list the faults and exit")
    a = ap.parse_args(argv)
    if a.list:
        for f in FAULTS:
            print(f"{f.name:24s} {f.area:20s} {f.path:32s} {f.what}")
        return 0
    chosen = [f for f in FAULTS if not a.faults or f.name in a.faults.split(",")]
    unknown = set(a.faults.split(",")) - {f.name for f in FAULTS} - {""}
    if unknown:
        ap.error(f"unknown faults: {', '.join(sorted(unknown))}")
    selection = default_selection(chosen) if a.tests is None else (["tests"] if a.tests == ["all"] else a.tests)
    rev = subprocess.run(["git", "rev-parse", "--short", a.rev], cwd=ROOT, capture_output=True, text=True,
                         check=True).stdout.strip()
    work = Path(a.workdir) if a.workdir else Path(tempfile.mkdtemp(prefix="morphik-mutate-"))
    copy = Copy(work, a.rev)
    t_start = time.time()
    rows = []
    try:
        log(f"copy of {rev} and a venv in {work}")
        copy.make()
        ok, out = copy.build()
        if not ok:
            raise RuntimeError(f"the clean copy does not build:\n{out}")
        log(f"baseline: {len(selection)} test selections")
        base_failed, base_passed, base_s, note = copy.tests(selection, "baseline", a.timeout)
        log(f"baseline: {len(base_passed)} passed, {len(base_failed)} failed in {base_s:.0f} s {note}")
        order = [f for f in chosen if not f.cpp] + [f for f in chosen if f.cpp]  # C++ faults last: one build each
        for f in order:
            try:
                text = apply(copy, f)
            except ValueError as e:
                rows.append((f, "stale", set(), 0.0, [str(e)]))
                continue
            built, out = copy.build() if f.cpp else (True, "")
            if not built:
                rows.append((f, "build failed", set(), 0.0, out.strip().splitlines()[-1:]))
                revert(copy, f, text)
                continue
            failed, _, secs, note = copy.tests(selection, f.name, a.timeout)
            revert(copy, f, text)
            caught = failed - base_failed
            designed = {t for t in caught if any(t.startswith(p) for p in f.expect)}
            verdict = "as designed" if designed else ("by accident" if caught else "**missed**")
            rows.append((f, verdict, caught, secs, [note] if note else []))
            log(f"{f.name}: {verdict} ({len(caught)} tests: {short(designed or caught)}) in {secs:.0f} s")
    finally:
        if not a.keep:
            shutil.rmtree(work, ignore_errors=True)
        elif work.exists():
            log(f"kept {work}")
    report = render(rows, rev, selection, base_failed, base_passed, time.time() - t_start, a)
    print(report)
    if not a.no_write:
        Path(a.out).write_text(report)
        log(f"wrote {a.out}")
    return 0 if all(v == "as designed" for _, v, *_ in rows) else 1


def render(rows, rev, selection, base_failed, base_passed, seconds, a) -> str:
    n_ok = sum(v == "as designed" for _, v, *_ in rows)
    cmd = "python scripts/mutate.py" + (f" --faults {a.faults}" if a.faults else "") + \
          (f" --tests {' '.join(a.tests)}" if a.tests is not None else "")
    lines = [
        "# Faults on purpose (`scripts/mutate.py`)", "",
        f"Each fault below was applied alone to a copy of the tree at `{rev}`, built (one job) into a throwaway "
        "venv and judged by the test subset below. **Caught as designed**: a test written for that behaviour failed "
        "(it is listed); *by accident*: only other tests failed. Tests that failed on the clean copy do not count.", "",
        f"Command: `{cmd}` ({datetime.date.today().isoformat()}, {seconds / 60:.0f} min on this machine).", "",
        f"Test subset ({len(base_passed)} tests passed on the clean copy, {len(base_failed)} failed there"
        + (f": {short(base_failed, 6)}" if base_failed else "") + "): " + ", ".join(f"`{s}`" for s in selection) + ".", "",
        f"**{n_ok} of {len(rows)} faults caught as designed.**", "",
        "| fault | area | change | caught | by the tests written for it | tests failing | s |",
        "|---|---|---|---|---|---|---|",
    ]
    for f, verdict, caught, secs, notes in rows:
        designed = {t for t in caught if any(t.startswith(p) for p in f.expect)}
        extra = "; ".join(notes)
        lines.append(f"| `{f.name}` | {f.area} | {f.what} (`{f.path}`) | {verdict}{' (' + extra + ')' if extra else ''} | "
                     f"{short(designed) if designed else '-'} | {len(caught)} | {secs:.0f} |")
    lines += ["", "Tests written for each fault (id prefixes): " + "; ".join(
        f"`{f.name}`: " + ", ".join(f"`{p.split('/')[-1]}`" for p in f.expect) for f, *_ in rows) + ".", ""]
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())

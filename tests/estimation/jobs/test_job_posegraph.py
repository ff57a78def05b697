"""``calgraph posegraph``: JSON contract, recording, writing, errors."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from calgraph.datasets.gtsam_data import posegraph_file
from calgraph.datasets.posegraph_io import read_g2o
from calgraph.estimation.state.rerun_sink import read_entity_rows


def test_default_run_json_has_the_documented_keys_and_gtsam_cost(cli):
    r = cli("posegraph", "--json", "--out", "pg.rrd")
    assert r.code == 0, r.stderr
    out = r.json
    for key in ("poses", "edges", "initial_cost", "final_cost", "sesync_cost", "iterations", "time_s", "certified"):
        assert key in out
    assert (out["poses"], out["edges"]) == (27, 44)
    # final cost in gtsam's 0.5*sum convention: gtsam's own graph (same file) at our solution would be the same
    # objective; compare with a plain gtsam LM run from the file's vertices
    gg, vv = gtsam.readG2o(str(posegraph_file("pose3example-grid").path), True)
    gg.add(gtsam.PriorFactorPose3(0, vv.atPose3(0), gtsam.noiseModel.Isotropic.Sigma(6, 1e-6)))
    ref = gtsam.LevenbergMarquardtOptimizer(gg, vv).optimize()
    assert out["final_cost"] == pytest.approx(gg.error(ref), rel=1e-6)
    assert out["certified"] is None and out["sesync_cost"] is None


def test_sesync_weights_with_certificate_and_recording(cli, tmp_path):
    r = cli(
        "posegraph", "--dataset", "pose3example-grid", "--weights", "sesync", "--certify", "--json", "--out", "c.rrd"
    )
    assert r.code == 0, r.stderr
    assert r.json["certified"] is True
    assert r.json["sesync_cost"] == r.json["final_cost"]
    rows = read_entity_rows(tmp_path / "c.rrd")
    assert rows["/posegraph/cost"] == r.json["iterations"] + 1
    for ent in (
        "/posegraph/initial/trajectory",
        "/posegraph/optimised/trajectory",
        "/posegraph/optimised/loop_closures",
    ):
        assert ent in rows


def test_cross_check_and_write(cli, tmp_path):
    r = cli("posegraph", "--dataset", "pose2example", "--cross-check", "--write", "opt.g2o", "--json", "--out", "x.rrd")
    assert r.code == 0, r.stderr
    assert r.json["cross_check"]["relative_cost_difference"] < 1e-8
    g = read_g2o(tmp_path / "opt.g2o")
    assert len(g.edges) == r.json["edges"] and len(g.poses) == r.json["poses"]


def test_unknown_tags_warn_on_stderr(cli):
    r = cli("posegraph", "--dataset", "w100", "--json", "--out", "w.rrd")
    assert r.code == 0
    assert "unread tag 'EQUIV'" in r.stderr
    assert r.json["unknown_tags"] == {"EQUIV": 40}


@pytest.mark.parametrize(
    "text, words",
    [
        ("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0\n", "bad.g2o:2"),
        (
            "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nVERTEX_SE2 2 1 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n",
            "disconnected",
        ),
    ],
)
def test_bad_input_exits_2_with_a_named_error(cli, tmp_path, text, words):
    (tmp_path / "bad.g2o").write_text(text)
    r = cli("posegraph", "--input", "bad.g2o", "--out", "b.rrd")
    assert r.code == 2
    assert words in r.stderr
    assert not (tmp_path / "b.rrd").exists()


def test_ground_truth_metrics_and_marginals(cli, tmp_path):
    r = cli("posegraph", "--dataset", "pose2example", "--write", "opt.g2o", "--json", "--out", "a.rrd")
    assert r.code == 0, r.stderr
    # the same deterministic solve against its own written result: zero trajectory error
    r2 = cli("posegraph", "--dataset", "pose2example", "--ground-truth", "opt.g2o", "--marginals", "0,3", "--json")
    assert r2.code == 0, r2.stderr
    assert r2.json["ate_rmse_m"] < 1e-9 and r2.json["rpe_rmse_m"] < 1e-9
    cov0 = r2.json["marginals"]["0"]
    cov3 = r2.json["marginals"]["3"]
    assert max(abs(x) for row in cov0 for x in row) < 1e-10  # the gauge-anchored pose
    assert min(cov3[k][k] for k in range(3)) > 0
    r3 = cli("posegraph", "--dataset", "pose2example", "--marginals", "99", "--json")
    assert r3.code == 2


def test_chordal_failure_is_one_warning_line_not_a_traceback(cli, tmp_path):
    # a chain with ids 0, 2, 4, ...: LAGO (gtsam.lago.initialize) throws IndexError map::at on it
    lines = [f"VERTEX_SE2 {2 * v} {v} 0 0" for v in range(6)]
    lines += [f"EDGE_SE2 {2 * v} {2 * v + 2} 1 0 0 1 0 0 1 0 1" for v in range(5)] + ["EDGE_SE2 0 10 5 0 0 1 0 0 1 0 1"]
    (tmp_path / "gaps.g2o").write_text("\n".join(lines) + "\n")
    r = cli("posegraph", "--input", "gaps.g2o", "--init", "chordal", "--json", "--out", "g.rrd")
    assert r.code == 0, r.stderr
    warn = [ln for ln in r.stderr.splitlines() if ln.startswith("warning: --init chordal")]
    assert warn == [
        "warning: --init chordal fell back to shonan (chordal failed: gtsam lago.initialize raised IndexError: map::at)"
    ]
    assert "Traceback" not in r.stderr
    assert r.json["init"].startswith("shonan (chordal failed")
    assert r.json["final_cost"] == pytest.approx(0.0, abs=1e-12)  # consistent measurements: zero cost


def _indefinite_3d(tmp_path) -> str:
    """A 3-D triangle whose third edge (line 6) has an indefinite information: blocks I and 2 I, coupling 2 I."""
    info = np.block([[np.eye(3), 2 * np.eye(3)], [2 * np.eye(3), 2 * np.eye(3)]])
    good = " ".join(map(repr, np.eye(6)[np.triu_indices(6)].tolist()))
    bad = " ".join(map(repr, info[np.triu_indices(6)].tolist()))
    text = (
        "VERTEX_SE3:QUAT 0 0 0 0 0 0 0 1\nVERTEX_SE3:QUAT 1 1 0 0 0 0 0 1\nVERTEX_SE3:QUAT 2 1 1 0 0 0 0 1\n"
        f"EDGE_SE3:QUAT 0 1 1.1 0 0 0 0 0 1 {good}\nEDGE_SE3:QUAT 1 2 0 0.9 0.1 0 0 0.05 0.99875 {good}\n"
        f"EDGE_SE3:QUAT 0 2 1 1 0 0 0 0 1 {bad}\n"
    )
    (tmp_path / "indef.g2o").write_text(text)
    return "indef.g2o"


def test_indefinite_information_names_the_line_and_the_way_out(cli, tmp_path):
    name = _indefinite_3d(tmp_path)
    r = cli("posegraph", "--input", name, "--weights", "file", "--out", "i.rrd")
    assert r.code == 2
    assert "indef.g2o:6:" in r.stderr and "smallest eigenvalue -0.562" in r.stderr
    assert "--weights sesync" in r.stderr and "Traceback" not in r.stderr
    r = cli("posegraph", "--input", name, "--weights", "sesync", "--certify", "--json", "--out", "i.rrd")
    assert r.code == 0, r.stderr
    assert r.json["certified"] is True and r.json["final_cost"] < r.json["initial_cost"]


def test_toro_edge2_in_g2o_order_is_read_and_noted(cli):
    from calgraph.datasets.gtsam_data import gtsam_data_dir

    r = cli("posegraph", "--input", str(gtsam_data_dir() / "w100_30.g2o"), "--json", "--out", "w.rrd")
    assert r.code == 0, r.stderr
    assert "note: 59 EDGE2 line(s) have their information in g2o order, read as such" in r.stderr
    assert (r.json["poses"], r.json["edges"]) == (30, 59)


def test_certify_sets_sesync_weights_with_a_notice_and_rejects_file_weights_before_reading(cli, tmp_path):
    r = cli("posegraph", "--dataset", "pose3example-grid", "--certify", "--json", "--out", "c.rrd")
    assert r.code == 0, r.stderr
    assert "note: --certify solves the SE-Sync objective (--weights sesync)" in r.stderr
    assert r.json["weights"] == "sesync" and r.json["certified"] is True
    assert r.json["sesync_cost"] == r.json["final_cost"]
    # explicit --weights file: an error naming the need, before the (missing) input is read
    r = cli("posegraph", "--input", "missing.g2o", "--weights", "file", "--certify", "--out", "x.rrd")
    assert r.code == 2
    assert "--certify" in r.stderr and "use --weights sesync" in r.stderr and "not found" not in r.stderr
    assert not (tmp_path / "x.rrd").exists()
    h = cli("posegraph", "--help")
    assert h.code == 0
    text = " ".join(h.stdout.split())
    assert "it is for the SE-Sync objective, so it sets --weights sesync (with --weights file it is an error)" in text
    assert "(default file, or sesync with --certify)" in text


def test_landmark_graph_is_solved_and_certify_says_it_is_for_pose_only_graphs(cli):
    import json

    from calgraph.datasets.gtsam_data import gtsam_data_dir

    f = str(gtsam_data_dir() / "victoriaPark_reduced_1k.g2o")
    r = cli("posegraph", "--input", f, "--json", "--out", "v.rrd")
    assert r.code == 0, r.stderr
    out = json.loads(r.stdout)
    assert (out["edges"], out["observations"], out["landmarks"]) == (999, 606, 48)  # 48 distinct landmark ids
    assert out["final_cost"] < out["initial_cost"] and "unread tag" not in r.stderr
    r = cli("posegraph", "--input", f, "--certify", "--out", "v2.rrd")
    assert r.code == 2
    assert "the SE-Sync certificate (--certify) is for pose-only graphs" in r.stderr and "606 observations" in r.stderr
    assert "Traceback" not in r.stderr


def _tum_ground_truth_of_the_solution(cli, tmp_path):
    """Solve pose3example-grid; write a TUM ground truth = Sim(3)(scale 2) of the solution with 1 mm noise, at
    stamps 100 + 0.1 k (2 ms jitter), vertices 5 and 17 missing, decoy lines 0.05 s off; and the vertices' stamps
    0.1 k on a clock 100 s behind."""
    from calgraph.datasets.posegraph_io import write_tum
    from calgraph.estimation.posegraph import as_transforms

    r = cli("posegraph", "--dataset", "pose3example-grid", "--write", "opt.g2o", "--json", "--out", "s.rrd")
    assert r.code == 0, r.stderr
    g = read_g2o(tmp_path / "opt.g2o")
    ids = sorted(g.poses)
    est = as_transforms(np.stack([g.poses[v] for v in ids]))
    rng = np.random.default_rng(4)
    S = gtsam.Similarity3(gtsam.Rot3.RzRyRx(0.3, 0.2, -1.1), np.array([5.0, -2.0, 1.0]), 2.0)
    gt = np.stack([S.transformFrom(gtsam.Pose3(T)).matrix() for T in est])
    gt[:, :3, 3] += rng.normal(scale=1e-3, size=(len(gt), 3))
    keep = [k for k in range(len(ids)) if k not in (5, 17)]
    t_gt = 100 + 0.1 * np.arange(len(ids)) + rng.uniform(-0.002, 0.002, len(ids))
    decoy_t = t_gt[keep] + 0.05
    decoys = gt[keep].copy()
    decoys[:, :3, 3] += 50.0
    order = np.argsort(np.concatenate([t_gt[keep], decoy_t]))
    write_tum(
        tmp_path / "gt.tum", np.concatenate([t_gt[keep], decoy_t])[order], np.concatenate([gt[keep], decoys])[order]
    )
    (tmp_path / "stamps.txt").write_text("# vertex stamps\n" + "".join(f"{0.1 * k!r}\n" for k in range(len(ids))))
    return est, gt, keep


def _evo_numbers(est, gt, align, pairs):
    """evo's ATE (positions after the Umeyama alignment) and RPE (E_ij translation norm) formulas."""
    from calgraph.estimation.geometry import umeyama

    a = umeyama(gt[:, :3, 3], est[:, :3, 3], with_scale=align == "sim3")
    p = a.scale * est[:, :3, 3] @ a.R_a_b.T + a.t_a_b
    ate = np.sqrt(np.mean(np.sum((gt[:, :3, 3] - p) ** 2, axis=1)))
    P = est.copy()
    if align == "sim3":
        P[:, :3, 3] *= a.scale
    inv = np.linalg.inv
    t = [np.linalg.norm((inv(inv(gt[i]) @ gt[j]) @ (inv(P[i]) @ P[j]))[:3, 3]) for i, j in pairs]
    return ate, np.sqrt(np.mean(np.square(t))), a.scale


def test_tum_ground_truth_paired_by_time_with_offset_sim3_and_scale_corrected_rpe(cli, tmp_path):
    est, gt, keep = _tum_ground_truth_of_the_solution(cli, tmp_path)
    r = cli(
        "posegraph", "--dataset", "pose3example-grid", "--ground-truth", "gt.tum", "--stamps", "stamps.txt",
        "--t-offset", "100", "--align", "sim3", "--delta", "2", "--json", "--out", "m.rrd",
    )  # fmt: skip
    assert r.code == 0, r.stderr
    m = r.json["metrics"]
    assoc = m["association"]
    assert (assoc["by"], assoc["pairs"], assoc["estimate_poses"], assoc["ground_truth_poses"]) == (
        "timestamp",
        25,
        27,
        50,
    )
    assert assoc["max_abs_dt_s"] <= 0.002 + 1e-9  # the jitter; no decoy (0.05 s away) was taken
    # evo's numbers on the 25 paired poses: consecutive pairs 2 frames apart (0, 2), (2, 4), ... of the paired list
    e, g = est[keep], gt[keep]
    pairs = [(i, i + 2) for i in range(0, 25 - 2, 2)]
    ate, rpe, scale = _evo_numbers(e, g, "sim3", pairs)
    assert r.json["ate_rmse_m"] == pytest.approx(ate, rel=1e-9)
    assert r.json["rpe_rmse_m"] == pytest.approx(rpe, rel=1e-9)
    assert m["scale"] == pytest.approx(scale, rel=1e-12) and m["scale"] == pytest.approx(2.0, rel=1e-3)
    assert m["rpe"]["count"] == len(pairs) == 12 and m["rpe"]["scale_corrected"] is True
    assert r.json["ate_rmse_m"] < 3e-3 and r.json["rpe_rmse_m"] < 5e-3  # the 1 mm noise, once the scale is known
    # rigid alignment cannot explain the scale: large errors, and an RPE without scale correction
    r = cli(
        "posegraph", "--dataset", "pose3example-grid", "--ground-truth", "gt.tum", "--stamps", "stamps.txt",
        "--t-offset", "100", "--align", "se3", "--delta", "2", "--json", "--out", "m.rrd",
    )  # fmt: skip
    assert r.code == 0, r.stderr
    ate, rpe, _ = _evo_numbers(e, g, "se3", pairs)
    assert r.json["ate_rmse_m"] == pytest.approx(ate, rel=1e-9) and r.json["ate_rmse_m"] > 0.1
    assert r.json["rpe_rmse_m"] == pytest.approx(rpe, rel=1e-9) and r.json["rpe_rmse_m"] > 0.1
    # human output names the pairing, alignment and RPE pairs
    r = cli(
        "posegraph", "--dataset", "pose3example-grid", "--ground-truth", "gt.tum", "--stamps", "stamps.txt",
        "--t-offset", "100", "--align", "sim3", "--delta", "4", "--delta-unit", "m", "--all-pairs", "--out", "m.rrd",
    )  # fmt: skip
    assert r.code == 0, r.stderr
    assert "25 poses paired by timestamp; ATE (sim3, scale 1.9999" in r.stdout
    assert "RPE (4 m, all pairs, " in r.stdout and "scale-corrected" in r.stdout


def test_ground_truth_pairing_errors_name_the_option(cli, tmp_path):
    from calgraph.datasets.posegraph_io import write_tum

    est, _, _ = _tum_ground_truth_of_the_solution(cli, tmp_path)
    base = ("posegraph", "--dataset", "pose3example-grid", "--out", "e.rrd")
    # a TUM file as long as the graph pairs line by line, whatever its stamps
    write_tum(tmp_path / "same.tum", 1000.0 + 3.0 * np.arange(len(est)), est)
    r = cli(*base, "--ground-truth", "same.tum", "--align", "none", "--json")
    assert r.code == 0, r.stderr
    assert r.json["metrics"]["association"] == {"by": "line order", "pairs": 27}
    assert r.json["ate_rmse_m"] < 1e-9 and r.json["rpe_rmse_m"] < 1e-9
    # the vertices' stamps may come as a TUM file (its first column), e.g. the trajectory the graph was built from
    write_tum(tmp_path / "stamps.tum", 0.1 * np.arange(len(est)), est)
    r = cli(
        *base, "--ground-truth", "gt.tum", "--stamps", "stamps.tum", "--t-offset", "100", "--align", "sim3", "--json"
    )
    assert r.code == 0, r.stderr
    assert r.json["metrics"]["association"]["pairs"] == 25 and r.json["ate_rmse_m"] < 3e-3
    (tmp_path / "e.rrd").unlink()  # the failures below must write none
    # without the offset, no stamp is within 0.01 s
    r = cli(*base, "--ground-truth", "gt.tum", "--stamps", "stamps.txt")
    assert r.code == 2 and "no timestamps of the estimate and the ground truth match within 0.01 s" in r.stderr
    # a TUM ground truth of another length without --stamps
    r = cli(*base, "--ground-truth", "gt.tum")
    assert r.code == 2 and "has 50 poses and the graph 27" in r.stderr and "--stamps" in r.stderr
    # stamps for the wrong number of vertices
    (tmp_path / "short.txt").write_text("0\n0.1\n")
    r = cli(*base, "--ground-truth", "gt.tum", "--stamps", "short.txt")
    assert r.code == 2 and "2 timestamps for 27 vertices" in r.stderr
    (tmp_path / "bad.txt").write_text("0\n0.1 0.2\n")
    r = cli(*base, "--ground-truth", "gt.tum", "--stamps", "bad.txt")
    assert r.code == 2 and "bad.txt:2" in r.stderr and "one timestamp" in r.stderr
    # --stamps with a g2o ground truth (matched by vertex id), or without any ground truth
    r = cli(*base, "--ground-truth", "opt.g2o", "--stamps", "stamps.txt")
    assert r.code == 2 and "matched to the solution by vertex id" in r.stderr
    r = cli(*base, "--stamps", "stamps.txt")
    assert r.code == 2 and "--stamps" in r.stderr
    r = cli(*base, "--ground-truth", "opt.g2o", "--delta", "1.5")
    assert r.code == 2 and "--delta" in r.stderr and "positive integer" in r.stderr
    assert not (tmp_path / "e.rrd").exists()


def test_2d_solution_against_a_tum_ground_truth(cli, tmp_path):
    from calgraph.datasets.posegraph_io import write_tum
    from calgraph.estimation.posegraph import as_transforms

    r = cli("posegraph", "--dataset", "pose2example", "--write", "opt.g2o", "--json", "--out", "a.rrd")
    assert r.code == 0, r.stderr
    g = read_g2o(tmp_path / "opt.g2o")
    P = as_transforms(np.stack([g.poses[v] for v in sorted(g.poses)]))
    T = np.eye(4)
    T[:2, :2] = [[0.0, -1.0], [1.0, 0.0]]  # a quarter turn about z and a shift: rigid, so SE(2)-aligned ATE is 0
    T[:2, 3] = [3.0, -4.0]
    write_tum(tmp_path / "gt.tum", np.arange(len(P)) * 0.5, np.einsum("ab,nbc->nac", T, P))
    (tmp_path / "t.txt").write_text("".join(f"{k * 0.5 + 0.004!r}\n" for k in range(len(P))))
    r = cli("posegraph", "--dataset", "pose2example", "--ground-truth", "gt.tum", "--stamps", "t.txt", "--json")
    assert r.code == 0, r.stderr
    assert r.json["metrics"]["association"]["pairs"] == len(P)
    assert r.json["ate_rmse_m"] < 1e-9 and r.json["rpe_rmse_m"] < 1e-9 and r.json["rpe_rot_rmse_deg"] < 1e-6
    r = cli("posegraph", "--dataset", "pose2example", "--ground-truth", "gt.tum", "--align", "none", "--json")
    assert r.code == 0, r.stderr
    assert r.json["ate_rmse_m"] > 1 and r.json["rpe_rmse_m"] < 1e-9  # RPE does not see a rigid motion

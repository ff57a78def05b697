"""Next-best hand/eye stations: the information is the estimator's, the greedy pick is the brute-force best,
proposals are feasible by independent forward kinematics and projection, and a one-axis session gets the
missing rotation."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pinocchio as pin
import pytest

from calgraph.datasets.handeye_json import save_handeye_json
from calgraph.datasets.handeye_synth import make_degenerate_session
from calgraph.estimation.errors import InputError
from calgraph.estimation.geometry import PinholeCamera, invert_transform, project_points, so3_log
from calgraph.estimation.handeye import HandEyeSigmas, calibrate
from calgraph.estimation.handeye.observability import motion_advice, stacked_jacobian
from calgraph.estimation.handeye.planning import (
    criterion_value,
    example_truth,
    linearisation_point,
    load_robot,
    plan_stations,
    sample_candidates,
    session_information,
    simulate_session,
    x_covariance,
)
from calgraph.estimation.jobs import job_function
from calgraph.perception.chessboard import DEFAULT_BOARD

CAM = PinholeCamera()
PTS = DEFAULT_BOARD.points


@pytest.fixture(scope="module")
def ur5():
    return load_robot(robot="ur5_limited")


@pytest.fixture(scope="module")
def scene(ur5):
    """Truth, a 4-station noisy session and 40 feasible candidates on the UR5 (seeded)."""
    rng = np.random.default_rng(11)
    X, Y = example_truth(rng)
    kw = dict(setup="eye_in_hand", X=X, Y=Y, camera=CAM)
    cands = sample_candidates(ur5, n=44, rng=rng, board_points=PTS, **kw)
    session = simulate_session(ur5, cands.q[:4], board=DEFAULT_BOARD, rng=rng, **kw)
    return X, Y, session, cands.subset(np.arange(4, 44))


@pytest.mark.parametrize("measurement, residual", [("pose", "pose"), ("pixels", "reprojection")])
def test_the_session_information_is_what_gtsam_marginals_invert(ur5, scene, measurement, residual):
    X, Y, _, cands = scene
    data = simulate_session(
        ur5, cands.q[:10], setup="eye_in_hand", X=X, Y=Y, board=DEFAULT_BOARD, camera=CAM,
        rng=np.random.default_rng(3), measurement=measurement,
    )  # fmt: skip
    res = calibrate(data, residual=residual)
    L = session_information(data, res.X, res.Y, residual=residual, T_base_hand=res.T_base_hand).sum(axis=0)
    C, G = x_covariance(L), res.cov_X
    d, g = np.sqrt(np.diag(C)), np.sqrt(np.diag(G))
    np.testing.assert_allclose(d, g, rtol=1e-4)  # the 1-sigmas
    # correlations (gtsam linearises the hand priors at their small residual, we at zero: ~1e-4 apart)
    np.testing.assert_allclose(C / np.outer(d, d), G / np.outer(g, g), atol=1e-3)


def _brute_force_criterion(session, T_lin, X, Y, H_new, criterion, prior):
    """The criterion of session + one station, from the full (12 + 6N)-column Jacobian (no elimination)."""
    B = invert_transform(X) @ invert_transform(H_new) @ Y
    pc = PTS @ B[:3, :3].T + B[:3, 3]
    uv = project_points(pc, CAM.K, np.asarray(CAM.dist))
    both = replace(
        session,
        T_base_hand=np.concatenate([T_lin, H_new[None]]),
        pixels=np.concatenate([session.pixels, uv[None]]),
        T_cam_target=None,
        truth=None,
        joints=None,
    )
    _, J = stacked_jacobian(both, X, Y, "reprojection", with_hands=True)
    info = J.T @ J
    info[:12, :12] += prior
    cov = np.linalg.inv(info)[:6, :6]
    return float(criterion_value(cov, criterion))


@pytest.mark.parametrize("criterion", ["D", "E"])
def test_the_proposed_station_beats_every_candidate_by_brute_force(ur5, scene, criterion):
    _, _, session, cands = scene
    cands = cands.subset(np.arange(16))
    plan = plan_stations(ur5, session=session, k=1, criterion=criterion, candidates=cands)
    X, Y, T_lin, degenerate = linearisation_point(session, "reprojection")
    assert not degenerate
    np.testing.assert_allclose(plan.X, X, atol=1e-12)
    s = np.array([np.radians(30.0)] * 3 + [0.5] * 3)
    prior = np.diag(np.concatenate([s, s]) ** -2.0)
    values = np.array([_brute_force_criterion(session, T_lin, X, Y, h, criterion, prior) for h in cands.T_base_hand])
    chosen = int(np.flatnonzero(np.all(np.isclose(cands.q, plan.q[0]), axis=1))[0])
    assert values[chosen] >= values.max() - 1e-9 * abs(values.max())
    assert values.max() - values.min() > 0.1 * abs(values.max())  # the candidates differ: the pick is a choice
    # the reported gain is the brute-force increase over the session alone
    _, J0 = stacked_jacobian(replace(session, T_base_hand=T_lin), X, Y, "reprojection", with_hands=True)
    info0 = J0.T @ J0
    info0[:12, :12] += prior
    base = float(criterion_value(np.linalg.inv(info0)[:6, :6], criterion))
    assert plan.gains[0] == pytest.approx(values[chosen] - base, rel=1e-6)


def _independent_checks(urdf_path: str, hand_frame: str, plan, max_tilt_deg: float) -> None:
    """Limits, forward kinematics, projection (OpenCV) and tilt, from a fresh pinocchio model."""
    model = pin.buildModelFromUrdf(urdf_path)
    data = model.createData()
    fid = model.getFrameId(hand_frame)
    lo, hi = model.lowerPositionLimit, model.upperPositionLimit
    for q, H_plan in zip(plan.q, plan.T_base_hand, strict=True):
        assert np.all(q >= lo) and np.all(q <= hi)
        pin.framesForwardKinematics(model, data, q)
        assert min(data.oMi[j].translation[2] for j in range(1, model.njoints)) > 0.0  # above the table
        H = data.oMf[fid].homogeneous
        np.testing.assert_allclose(H, H_plan, atol=1e-12)
        in_hand = plan.setup == "eye_in_hand"
        T_base_cam = H @ plan.X if in_hand else plan.X
        T_base_target = plan.Y if in_hand else H @ plan.Y
        T_cam_target = np.linalg.inv(T_base_cam) @ T_base_target
        pc = (T_cam_target[:3, :3] @ PTS.T).T + T_cam_target[:3, 3]
        assert np.all(pc[:, 2] > 0)
        rvec, _ = cv2.Rodrigues(T_cam_target[:3, :3])
        uv, _ = cv2.projectPoints(PTS, rvec, T_cam_target[:3, 3], CAM.K, np.asarray(CAM.dist))
        uv = uv.reshape(-1, 2)
        assert np.all((uv[:, 0] >= 0) & (uv[:, 0] < CAM.width) & (uv[:, 1] >= 0) & (uv[:, 1] < CAM.height))
        cos = float(T_base_cam[:3, 2] @ T_base_target[:3, 2])  # optical axis vs board normal, in the base frame
        assert np.degrees(np.arccos(cos)) <= max_tilt_deg + 1e-9


@pytest.mark.parametrize("name, max_tilt", [("ur5_limited", 45.0), ("panda", 60.0)])
def test_proposals_are_within_the_limits_and_see_the_whole_board(name, max_tilt):
    robot = load_robot(robot=name)
    rng = np.random.default_rng(4)
    X, Y = example_truth(rng)
    if name == "panda":  # the panda is smaller: its board closer to the base
        Y[:2, 3] = (0.4, 0.0)
    plan = plan_stations(
        robot, X=X, Y=Y, setup="eye_in_hand", k=4, camera=CAM, board_points=PTS, n_candidates=40,
        max_tilt_deg=max_tilt, seed=1, floor_z=0.0,
    )  # fmt: skip
    # the panda's 4th and 6th joints have one-sided limits: a sampler ignoring them would fail here
    _independent_checks(robot.urdf, robot.hand_frame, plan, max_tilt)
    assert np.all(np.diff(np.max(plan.sigma_rot_deg_after, axis=1)) <= 1e-12)  # information only grows


def test_eye_to_hand_proposals_see_the_board_on_the_hand(ur5):
    """A fixed camera 1 m above the table, the board on the flange: the same checks, the other chain."""
    X = np.eye(4)
    X[:3, :3] = np.diag([1.0, -1.0, -1.0])  # looking down
    X[:3, 3] = (0.45, 0.0, 1.0)
    Y = np.eye(4)
    Y[:3, 3] = (-0.09, -0.11, 0.03)  # T_hand_target: the board's centre near the flange axis
    rng = np.random.default_rng(0)
    kw = dict(setup="eye_to_hand", X=X, Y=Y, camera=CAM)
    cands = sample_candidates(ur5, n=24, rng=rng, board_points=PTS, floor_z=0.0, **kw)
    session = simulate_session(ur5, cands.q[:4], board=DEFAULT_BOARD, rng=rng, **kw)
    plan = plan_stations(ur5, session=session, k=3, candidates=cands.subset(np.arange(4, 24)), floor_z=0.0)
    assert plan.setup == "eye_to_hand"
    _independent_checks(ur5.urdf, ur5.hand_frame, plan, 50.0)
    assert np.max(plan.sigma_trans_m_after[-1]) < 0.7 * np.max(plan.sigma_trans_m_before)


def test_a_one_axis_session_gets_rotation_about_a_missing_axis(ur5):
    rng = np.random.default_rng(2)
    X, Y = example_truth(rng)
    session = make_degenerate_session(
        "one_axis", n_stations=6, X=X, Y=Y, camera=CAM, measurement="pixels", seed=5,
        sigmas=HandEyeSigmas(),
    )  # fmt: skip
    advice = motion_advice(session)
    assert advice.missing == (1, 2)  # the reference: rotations about one axis only
    plan = plan_stations(ur5, session=session, k=1, n_candidates=60, seed=0)
    assert plan.degenerate_session
    H = np.asarray(session.T_base_hand)
    axis = advice.axes[0]
    w = np.array([so3_log(h[:3, :3].T @ plan.T_base_hand[0][:3, :3]) for h in H])  # hand frame
    across = np.degrees(np.linalg.norm(w - np.outer(w @ axis, axis), axis=1))
    assert across.min() > 15.0, across  # the advice asks for 15-30 deg across the axis
    both = replace(
        session,
        T_base_hand=np.concatenate([H, plan.T_base_hand]),
        T_cam_target=np.concatenate([session.T_cam_target, plan.T_cam_target]),
        pixels=None,
        target_points=None,
        truth=None,
    )
    after = motion_advice(both)
    assert after.missing == () and after.weak == ()
    k = int(np.argmax(np.abs(advice.axes[0])))  # the unobservable translation is along the rotation axis
    assert plan.sigma_trans_m_after[0][k] < 0.05 * plan.sigma_trans_m_before[k]


def test_bad_robot_options_name_the_option(tmp_path):
    with pytest.raises(InputError) as exc:
        load_robot(tmp_path / "no.urdf")
    assert exc.value.field == "--urdf"
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'/><joint name='j' type='revolute'></joint></robot>")
    with pytest.raises(InputError) as exc:
        load_robot(bad)
    assert exc.value.field == "--urdf"
    with pytest.raises(InputError) as exc:
        load_robot(robot="ur5", hand_frame="nosuchframe")
    assert exc.value.field == "--hand-frame"
    with pytest.raises(InputError) as exc:
        job_function("handeye-plan")(k=2)
    assert exc.value.field == "--urdf"
    with pytest.raises(InputError) as exc:
        job_function("handeye-plan")(robot="ur5", k=0)
    assert exc.value.field == "--k"


@pytest.fixture
def partial(ur5, scene, tmp_path) -> Path:
    f = tmp_path / "partial.json"
    save_handeye_json(scene[2], f)
    return f


@pytest.mark.slow
def test_the_cli_prints_and_writes_the_proposal(cli, partial, ur5):
    r = cli(
        "handeye-plan", "--input", str(partial), "--robot", "ur5_limited", "--k", "2", "--candidates", "12",
        "--json", "--write", "next.json", "--out", "p.rrd",
    )  # fmt: skip
    assert r.code == 0, r.stderr
    out = r.json
    assert len(out["stations"]) == 2 and out["n_stations_session"] == 4
    written = json.loads((partial.parent / "next.json").read_text())
    assert written["stations"] == out["stations"]
    for s in out["stations"]:
        assert ur5.within_limits(s["q"])
        np.testing.assert_allclose(ur5.fk(s["q"]), s["T_base_hand"], atol=1e-9)
    assert np.max(out["stations"][-1]["sigma_trans_m_after"]) < np.max(out["sigma_trans_m_before"])
    direct = job_function("handeye-plan")(
        input=str(partial), robot="ur5_limited", k=2, candidates=12, write=str(partial.parent / "d.json")
    )
    assert json.loads(json.dumps(direct["stations"], default=lambda a: a.tolist())) == out["stations"]
    human = cli("handeye-plan", "--input", str(partial), "--urdf", ur5.urdf, "--k", "1", "--candidates", "6")
    assert human.code == 0 and human.stdout.startswith("hand/eye plan: eye_in_hand, 4 stations recorded")
    assert f"robot {ur5.urdf}" in human.stdout  # a user's URDF file, not the packaged arm


def test_the_cli_refuses_a_missing_urdf_with_exit_2(cli, partial):
    r = cli("handeye-plan", "--input", str(partial), "--urdf", "nosuch.urdf", "--json")
    assert r.code == 2 and "--urdf" in r.json["error"]

"""Quasi-static body-velocity solve: balance, homogeneity, viscous closed form, reference agreement."""

import dataclasses

import numpy as np
import pytest

from contact_planner.core.robot import Friction, load_robot
from contact_planner.model import rft
from contact_planner.model.kinematics import foot_kinematics


def _random_problem(robot, n, seed, friction=None):
    rng = np.random.default_rng(seed)
    r = rng.uniform(-robot.shape_range, robot.shape_range, (n, 2))
    ang = rng.uniform(0, 2 * np.pi, n)
    rdot = np.stack([np.cos(ang), np.sin(ang)], -1) * rng.uniform(0.2, 3.0, (n, 1))
    stance = robot.patterns[rng.integers(0, len(robot.patterns), n)]
    kin = foot_kinematics(robot, r)
    fr = friction or robot.friction
    return kin, rdot, stance, rft.foot_problem(kin, rdot, rft.equal_load(stance), fr), fr


def _net_wrench(kin, forces):
    f = forces.sum(-2)
    tau = (kin.pos[..., 0] * forces[..., 1] - kin.pos[..., 1] * forces[..., 0]).sum(-1)
    return np.concatenate([f, tau[..., None]], -1)


@pytest.mark.parametrize("name", ["hexapod", "centipede"])
def test_coulomb_solution_balances_force_and_torque(name):
    robot = load_robot(name)
    kin, rdot, stance, fp, fr = _random_problem(robot, 400, 1)
    xi, info = rft.coulomb_solve(fp)
    assert info["unconverged"] <= 0.08 * len(xi)  # points whose balance stalls at round-off (1e-8 .. 1e-6)
    scale = rft.solver_scales(fp)
    forces = rft.foot_forces(fp, xi, fr, kin, eps=rft.EPS_FINAL * scale, kappa=rft.DELTA / scale)
    wrench = _net_wrench(kin, forces)
    # total load 1 N, forces O(mu): the floor is round-off of sticking-foot velocities
    assert np.abs(wrench).max() < 1e-5
    assert np.median(np.abs(wrench).max(-1)) < 1e-8  # the solver's balance tolerance
    # each foot's force stays inside its friction ellipse (up to the tie-break share)
    mag = np.linalg.norm(forces, axis=-1)
    assert np.all(mag <= rft.equal_load(stance) * 0.35 * (1 + 1e-3))
    # the pure Coulomb forces (no tie-break term) balance to the tie-break share
    pure = rft.foot_forces(fp, xi, fr, kin, eps=rft.EPS_FINAL * scale)
    assert np.abs(_net_wrench(kin, pure)).max() < 10 * rft.DELTA * 0.35


def test_coulomb_velocity_is_homogeneous_of_degree_one():
    robot = load_robot("hexapod")
    kin, rdot, stance, fp, fr = _random_problem(robot, 300, 2)
    xi = rft.coulomb_solve(fp)[0]
    for c in (0.1, 3.0, 25.0):
        fpc = rft.foot_problem(kin, c * rdot, rft.equal_load(stance), fr)
        xic = rft.coulomb_solve(fpc)[0]
        assert np.abs(xic - c * xi).max() <= 1e-9 * c * (1 + np.abs(xi).max())


def test_viscous_equals_closed_form_linear_solve():
    robot = dataclasses.replace(load_robot("hexapod"), friction=Friction("viscous", 1.0, 2.5))
    kin, rdot, stance, fp, fr = _random_problem(robot, 200, 3, robot.friction)
    xi = rft.solve_body_velocity(fp, "viscous")
    # independent: F_i = -N_i R diag(c) R^T v_i, sum F = 0, sum p x F = 0 (linear in xi)
    w = rft.equal_load(stance)
    h = kin.heading
    R = np.stack([np.stack([np.cos(h), -np.sin(h)], -1), np.stack([np.sin(h), np.cos(h)], -1)], -2)
    C = R @ np.diag([1.0, 2.5]) @ np.swapaxes(R, -1, -2)  # (n, F, 2, 2)
    p = kin.pos
    B = np.zeros(p.shape[:-1] + (2, 3))
    B[..., 0, 0] = B[..., 1, 1] = 1
    B[..., 0, 2], B[..., 1, 2] = -p[..., 1], p[..., 0]
    vs = kin.jac @ rdot[:, None, :, None]  # (n, F, 2, 1)
    T = np.zeros(p.shape[:-1] + (3, 2))  # wrench of a force at p: (Fx, Fy, p x F)
    T[..., 0, 0] = T[..., 1, 1] = 1
    T[..., 2, 0], T[..., 2, 1] = -p[..., 1], p[..., 0]
    M = np.einsum("nf,nfab,nfbc,nfcd->nad", w, T, C, B)
    b = -np.einsum("nf,nfab,nfbc,nfcd->na", w, T, C, vs)
    expected = np.linalg.solve(M, b[..., None])[..., 0]
    assert np.abs(xi - expected).max() < 1e-12


def test_batched_solver_matches_per_point_scipy():
    robot = load_robot("hexapod")
    kin, rdot, stance, fp, fr = _random_problem(robot, 25, 4)
    xi = rft.coulomb_solve(fp)[0]
    for i in range(25):
        ref = rft.coulomb_solve_reference(fp.G[i], fp.g[i], fp.w[i])
        # near sticking feet both stop at the round-off floor of the smoothed problem (~1e-8 .. 1e-7)
        assert np.abs(ref - xi[i]).max() < 2e-7


def test_no_relative_motion_means_no_body_motion():
    # shape velocity that moves only joint 2 with only segment-1 feet down:
    # feet of the rigid front part stick, so the body moves only by the shape change
    robot = load_robot("hexapod")
    stance = np.array([[1, 1, 1, 1, 0, 0]], bool)
    kin = foot_kinematics(robot, np.array([[0.3, -0.2]]))
    fp = rft.foot_problem(kin, np.array([[0.0, 1.0]]), rft.equal_load(stance), robot.friction)
    xi = rft.coulomb_solve(fp)[0]
    u = np.einsum("nfai,ni->nfa", fp.G, xi) + fp.g
    assert np.linalg.norm(u[0, :4], axis=-1).max() < 1e-8  # all four stance feet stick

"""The preconditioned L-BFGS: same optimum as a very long plain run, in a fraction of the iterations."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from tadreamer.planning import RobotConfig
from tadreamer.planning.optimizer import PieceProblem, _cholesky_maps, optimize_piece
from tadreamer.planning.timing import allocate, initial_control_points
from tadreamer.types import Mode


@pytest.fixture
def problem(wall_map):
    robot = RobotConfig()
    poly = wall_map.to_local(np.array([[1.5, 2.0, 0.2], [3.0, 5.5, 0.2], [5.0, 6.5, 0.2]]))
    length = float(np.sum(np.linalg.norm(np.diff(poly, axis=0), axis=1)))
    n, dt, pt, ps = allocate(length, 0.7, 0.7, 0.25)
    Q = initial_control_points(poly, n, (pt, ps))
    refs = wall_map.to_local(np.array([[3.0, 5.5, 0.2]]))
    return PieceProblem(Mode.GROUND, Q, dt, refs, np.array([0.5 * (n - 3)]), wall_map, robot)


def test_change_of_variables_keeps_the_gradient_exact(problem, rng):
    x0 = problem.initial()
    step_x, grad_y = _cholesky_maps(problem.quadratic_hessian(), len(problem.dims))

    def to_x(y):
        return x0 + step_x(y)

    y = rng.normal(scale=0.05, size=x0.shape)
    _, gx = problem.objective(to_x(y))
    gy = grad_y(gx)
    h = 1e-6
    num = np.array([
        (problem.objective(to_x(y + h * e))[0] - problem.objective(to_x(y - h * e))[0]) / (2 * h)
        for e in np.eye(len(y))[:: max(1, len(y) // 12)]
    ])  # fmt: skip
    assert np.allclose(gy[:: max(1, len(y) // 12)], num, rtol=1e-4, atol=1e-6)


@pytest.mark.slow
def test_preconditioned_lbfgs_converges_where_plain_lbfgs_stalls(problem):
    stop = problem.robot.planner.stopping  # 50 iterations
    tight = dataclasses.replace(
        stop, max_iterations=5000, gradient_tolerance=1e-10, relative_cost_tolerance=1e-13
    )
    plain = optimize_piece(problem, stop, precondition=False)
    plain_long = optimize_piece(problem, tight, precondition=False)
    fast = optimize_piece(problem, stop)
    best = optimize_piece(problem, tight)
    assert fast.cost <= best.cost * 1.01  # 50 preconditioned iterations: within 1 % of its optimum
    assert fast.cost <= plain_long.cost  # better than plain L-BFGS run (nearly) to the end
    assert plain.cost > 2 * fast.cost and plain.iterations == stop.max_iterations


@pytest.mark.parametrize(
    ("term", "field", "limit"),
    [("curvature", "curvature_margin", "max_curvature"), ("yaw_rate", "yaw_rate_margin", "max_yaw_rate")],
)
def test_soft_limit_margins_set_where_the_ground_costs_start(problem, term, field, limit):
    robot = problem.robot
    tight = dataclasses.replace(robot.ground, **{limit: 0.5 * getattr(robot.ground, limit)})

    def cost(margin: float) -> float:
        r = dataclasses.replace(
            robot, ground=tight, planner=dataclasses.replace(robot.planner, **{field: margin})
        )
        return dataclasses.replace(problem, robot=r, _cache={}).terms(problem.control_points)[term][0]

    assert cost(0.5) > cost(0.95) > cost(1.0) >= 0.0

"""Costs: every derivative against central finite differences, ramps, sums and the quadratic form."""

from __future__ import annotations

import numpy as np
import pytest

from gps.costs import (
    ActionCost, ActionCostConfig, EndEffectorCost, EndEffectorCostConfig, QuadraticCost, StateBoundsCost,
    StateBoundsCostConfig, StateCost, StateCostConfig, WeightedSumCost, cost_value, penalty_expansion, penalty_value,
    ramp_weights,
)
from gps.errors import ConfigError
from gps.samples import SampleBatch, StateLayout

LAYOUT = StateLayout((("joint_pos", 7), ("joint_vel", 7), ("ee_points", 9), ("ee_point_vel", 9)))
DU = 7
H = 1e-6


def make_batch(X, U, jacobians=None):
    return SampleBatch(X=X, U=U, noise=np.zeros_like(U), layout=LAYOUT, ee_jacobians=jacobians)


def random_xu(rng, N=2, T=4):
    return rng.normal(size=(N, T, LAYOUT.dim)), rng.normal(size=(N, T, DU))


class LinearArm:
    """Synthetic kinematics points = A q + b, so the Gauss–Newton expansion is exact."""

    def __init__(self, rng):
        self.A = 0.3 * rng.normal(size=(9, 7))
        self.b = 0.2 * rng.normal(size=9)

    def batch(self, X, U):
        X = X.copy()
        q = X[..., LAYOUT["joint_pos"]]
        X[..., LAYOUT["ee_points"]] = q @ self.A.T + self.b
        J = np.broadcast_to(self.A, X.shape[:2] + self.A.shape).copy()
        return make_batch(X, U, J)


def check_against_fd(cost, build, X, U, atol=1e-6, rtol=1e-5):
    """Compare lx, lu, lxx, luu, lux with central differences of l, lx and lu (per (n, t))."""
    e = cost.evaluate(build(X, U))

    def close(fd, analytic, what):
        np.testing.assert_allclose(analytic, fd, atol=atol, rtol=rtol, err_msg=what)

    def central(argument, k):
        """Central differences of l, lx and lu in coordinate k of X (argument 0) or of U (argument 1).
        Each (n, t) is independent, so the coordinate is perturbed at every (n, t) at once."""
        plus, minus = [X.copy(), U.copy()], [X.copy(), U.copy()]
        plus[argument][..., k] += H
        minus[argument][..., k] -= H
        ep, em = cost.evaluate(build(*plus)), cost.evaluate(build(*minus))
        return (ep.l - em.l) / (2 * H), (ep.lx - em.lx) / (2 * H), (ep.lu - em.lu) / (2 * H)

    for i in range(X.shape[-1]):
        dl, dlx, dlu = central(0, i)
        close(dl, e.lx[..., i], f"lx[{i}]")
        close(dlx, e.lxx[..., :, i], f"lxx[:, {i}]")
        close(dlu, e.lux[..., :, i], f"lux[:, {i}]")
    for j in range(U.shape[-1]):
        dl, dlx, dlu = central(1, j)
        close(dl, e.lu[..., j], f"lu[{j}]")
        close(dlu, e.luu[..., :, j], f"luu[:, {j}]")
        close(dlx, e.lux[..., j, :], f"lux[{j}, :]")
    np.testing.assert_allclose(e.lxx, np.swapaxes(e.lxx, -1, -2), atol=1e-12)
    np.testing.assert_allclose(e.luu, np.swapaxes(e.luu, -1, -2), atol=1e-12)
    return e


# --- ramps -----------------------------------------------------------------------------------------

def test_ramp_values():
    np.testing.assert_allclose(ramp_weights("constant", 4, 1.0), [1, 1, 1, 1])
    np.testing.assert_allclose(ramp_weights("linear", 4, 1.0), [0.25, 0.5, 0.75, 1.0])
    np.testing.assert_allclose(ramp_weights("quadratic", 4, 1.0), [0.0625, 0.25, 0.5625, 1.0])
    np.testing.assert_allclose(ramp_weights("final_only", 4, 1.0), [0, 0, 0, 1])
    np.testing.assert_allclose(ramp_weights("constant", 3, 10.0), [1, 1, 10])
    np.testing.assert_allclose(ramp_weights("linear", 4, 2.0), [0.25, 0.5, 0.75, 2.0])
    np.testing.assert_allclose(ramp_weights("final_only", 1, 5.0), [5.0])
    for mode in ("constant", "linear", "quadratic", "final_only"):
        assert ramp_weights(mode, 7, 3.0).shape == (7,)


def test_ramp_rejects_bad_mode_and_T():
    with pytest.raises(ValueError, match="constant.*linear.*quadratic.*final_only"):
        ramp_weights("exponential", 4, 1.0)
    with pytest.raises(ValueError, match="T"):
        ramp_weights("linear", 0, 1.0)


# --- penalties ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("kind", ["l2_l1", "log"])
@pytest.mark.parametrize("alpha", [1e-5, 1e-2, 1.0])
def test_penalty_gradient_and_hessian_against_fd(kind, alpha):
    rng = np.random.default_rng(0)
    d = 0.3 * rng.normal(size=(3, 5, 9))
    w = rng.uniform(0.5, 2.0, size=9)
    l1, l2 = 0.7, 1.3
    value, grad, hess = penalty_expansion(kind, d, w, l1, l2, alpha)
    assert value.shape == (3, 5) and grad.shape == (3, 5, 9) and hess.shape == (3, 5, 9, 9)
    s = np.sum(w * d**2, axis=-1)
    expected = 0.5 * l2 * s + l1 * (np.sqrt(alpha + s) if kind == "l2_l1" else np.log(alpha + s))
    np.testing.assert_allclose(value, expected, rtol=1e-12)
    for i in range(9):
        dp, dm = d.copy(), d.copy()
        dp[..., i] += H
        dm[..., i] -= H
        vp, gp, _ = penalty_expansion(kind, dp, w, l1, l2, alpha)
        vm, gm, _ = penalty_expansion(kind, dm, w, l1, l2, alpha)
        np.testing.assert_allclose(grad[..., i], (vp - vm) / (2 * H), atol=1e-6, rtol=1e-5)
        np.testing.assert_allclose(hess[..., :, i], (gp - gm) / (2 * H), atol=1e-5, rtol=1e-5)
    # the l1-like terms have a rank-one part: the Hessian is not diagonal
    off_diagonal = hess - np.einsum("...ii->...i", hess)[..., None] * np.eye(9)
    assert np.abs(off_diagonal).max() > 1e-3


def test_penalty_rejects_unknown_kind():
    with pytest.raises(ValueError, match="l2_l1"):
        penalty_expansion("huber", np.zeros((1, 3)), np.ones(3), 1.0, 1.0, 1.0)


# --- action cost -------------------------------------------------------------------------------------

def test_action_cost_value_and_fd():
    rng = np.random.default_rng(1)
    X, U = random_xu(rng)
    w = tuple(rng.uniform(0.1, 2.0, size=DU))
    cost = ActionCost(ActionCostConfig(weights=w))
    e = check_against_fd(cost, make_batch, X, U)
    np.testing.assert_allclose(e.l, 0.5 * np.sum(np.array(w) * U**2, axis=-1))
    np.testing.assert_allclose(e.luu[1, 2], np.diag(w))
    assert not e.lx.any() and not e.lxx.any() and not e.lux.any()


def test_action_cost_validation():
    with pytest.raises(ValueError, match="weights"):
        ActionCostConfig(weights=(1.0, -1.0))
    with pytest.raises(ValueError, match="weights"):
        ActionCostConfig(weights="abc")
    with pytest.raises(TypeError):
        ActionCostConfig(weights=(1.0,), wieghts=(1.0,))  # unknown key
    with pytest.raises(ValueError, match="dU"):
        ActionCost(ActionCostConfig(weights=(1.0,) * 3)).evaluate(make_batch(*random_xu(np.random.default_rng(0))))


# --- state cost --------------------------------------------------------------------------------------

@pytest.mark.parametrize("penalty,alpha", [("l2_l1", 1e-2), ("l2_l1", 1.0), ("log", 1e-2), ("log", 1.0)])
@pytest.mark.parametrize("ramp", ["constant", "quadratic"])
def test_state_cost_fd(penalty, alpha, ramp):
    rng = np.random.default_rng(2)
    X, U = random_xu(rng)
    config = StateCostConfig(slice_name="joint_vel", target=tuple(rng.normal(size=7)),
                             weights=tuple(rng.uniform(0.5, 2.0, size=7)), penalty=penalty,
                             l1=0.5, l2=2.0, alpha=alpha, ramp=ramp, final_weight=3.0)
    e = check_against_fd(StateCost(config), make_batch, X, U)
    outside = np.ones(LAYOUT.dim, bool)
    outside[LAYOUT["joint_vel"]] = False
    assert not e.lx[..., outside].any() and not e.lxx[..., outside, :].any()


def test_state_cost_value_and_ramp():
    rng = np.random.default_rng(3)
    X, U = random_xu(rng, T=5)
    target = tuple(rng.normal(size=7))
    flat = StateCost(StateCostConfig(slice_name="joint_pos", target=target)).evaluate(make_batch(X, U))
    d = X[..., LAYOUT["joint_pos"]] - np.array(target)
    np.testing.assert_allclose(flat.l, 0.5 * np.sum(d**2, axis=-1))
    ramped = StateCost(StateCostConfig(slice_name="joint_pos", target=target, ramp="linear",
                                       final_weight=4.0)).evaluate(make_batch(X, U))
    r = ramp_weights("linear", 5, 4.0)
    np.testing.assert_allclose(ramped.l, r * flat.l)
    np.testing.assert_allclose(ramped.lxx, r[:, None, None] * flat.lxx)


def test_state_cost_validation():
    ok = dict(slice_name="joint_pos", target=(0.0,) * 7)
    for field, bad in [("target", ()), ("weights", (1.0,) * 6), ("penalty", "l3"), ("ramp", "cubic"),
                       ("l1", -1.0), ("l2", float("nan")), ("alpha", 0.0), ("final_weight", -2.0),
                       ("slice_name", "")]:
        with pytest.raises(ValueError, match=field):
            StateCostConfig(**{**ok, field: bad})
    with pytest.raises(KeyError, match="joint_angles"):
        StateCost(StateCostConfig(slice_name="joint_angles", target=(0.0,) * 7)).evaluate(
            make_batch(*random_xu(np.random.default_rng(0))))
    with pytest.raises(ValueError, match="target"):
        StateCost(StateCostConfig(slice_name="joint_pos", target=(0.0,) * 3)).evaluate(
            make_batch(*random_xu(np.random.default_rng(0))))


# --- state bounds cost -------------------------------------------------------------------------------

def test_state_bounds_cost_fd_and_closed_form():
    rng = np.random.default_rng(5)
    X, U = random_xu(rng, N=3, T=6)
    lower, upper = tuple(-0.5 * np.ones(7)), tuple(np.linspace(0.2, 1.0, 7))
    config = StateBoundsCostConfig(slice_name="joint_pos", lower=lower, upper=upper, margin=0.1, weight=3.0)
    # Keep every entry away from the kinks, where a central difference straddles them.
    q = X[..., LAYOUT["joint_pos"]]
    for bound in (np.array(lower) + 0.1, np.array(upper) - 0.1):
        near = np.abs(q - bound) < 1e-3
        q[near] += 1e-2
    X[..., LAYOUT["joint_pos"]] = q
    e = check_against_fd(StateBoundsCost(config), make_batch, X, U)
    low, high = np.array(lower) + 0.1, np.array(upper) - 0.1
    beyond = np.maximum(low - q, 0.0) ** 2 + np.maximum(q - high, 0.0) ** 2
    np.testing.assert_allclose(e.l, 1.5 * beyond.sum(-1))
    inside = (q > low) & (q < high)
    assert inside.any() and (~inside).any()
    assert not e.lx[..., LAYOUT["joint_pos"]][inside].any()
    outside = np.ones(LAYOUT.dim, bool)
    outside[LAYOUT["joint_pos"]] = False
    assert not e.lx[..., outside].any() and not e.lxx[..., outside, :].any() and not e.lu.any()


def test_state_bounds_cost_validation():
    ok = dict(slice_name="joint_pos", lower=(0.0,) * 7, upper=(1.0,) * 7)
    for field, bad in [("lower", ()), ("upper", (1.0,) * 6), ("margin", -0.1), ("weight", float("inf")),
                       ("slice_name", "")]:
        with pytest.raises(ValueError, match=field):
            StateBoundsCostConfig(**{**ok, field: bad})
    with pytest.raises(ValueError, match="below its upper"):
        StateBoundsCostConfig(**{**ok, "upper": (0.0,) * 7})


# --- end-effector cost -------------------------------------------------------------------------------

@pytest.mark.parametrize("penalty", ["l2_l1", "log"])
@pytest.mark.parametrize("alpha", [1e-5, 1e-2, 1.0])
def test_end_effector_cost_exact_for_linear_kinematics(penalty, alpha):
    rng = np.random.default_rng(4)
    arm = LinearArm(rng)
    X, U = random_xu(rng)
    config = EndEffectorCostConfig(point_weights=tuple(rng.uniform(0.5, 2.0, size=9)), penalty=penalty,
                                   l1=0.3, l2=1.5, alpha=alpha, ramp="linear", final_weight=2.0,
                                   velocity_weight=0.7)
    e = check_against_fd(EndEffectorCost(config), arm.batch, arm.batch(X, U).X, U)
    # nothing on the points slice itself: the points enter only through q
    assert not e.lx[..., LAYOUT["ee_points"]].any()
    assert not e.lxx[..., LAYOUT["ee_points"], :].any()


def test_end_effector_cost_value():
    rng = np.random.default_rng(5)
    arm = LinearArm(rng)
    batch = arm.batch(*random_xu(rng))
    config = EndEffectorCostConfig(l1=0.1, l2=10.0, alpha=1e-5, velocity_weight=2.0)
    e = EndEffectorCost(config).evaluate(batch)
    d, v = batch.state("ee_points"), batch.state("ee_point_vel")
    s = np.sum(d**2, axis=-1)
    np.testing.assert_allclose(e.l, 5.0 * s + 0.1 * np.sqrt(1e-5 + s) + np.sum(v**2, axis=-1))


def test_end_effector_cost_validation():
    for field, bad in [("point_weights", (1.0,) * 4), ("penalty", "l1"), ("alpha", -1.0),
                       ("velocity_weight", -0.1), ("ramp", "step")]:
        with pytest.raises(ValueError, match=field):
            EndEffectorCostConfig(**{field: bad})
    batch = make_batch(*random_xu(np.random.default_rng(0)))
    with pytest.raises(ValueError, match="ee_jacobians"):
        EndEffectorCost(EndEffectorCostConfig()).evaluate(batch)
    arm = LinearArm(np.random.default_rng(0))
    with pytest.raises(ValueError, match="point_weights"):
        EndEffectorCost(EndEffectorCostConfig(point_weights=(1.0,) * 6)).evaluate(arm.batch(batch.X, batch.U))


# --- sums and the quadratic form ----------------------------------------------------------------------

def _costs(rng):
    action = ActionCost(ActionCostConfig(weights=tuple(rng.uniform(0.1, 1.0, size=DU))))
    state = StateCost(StateCostConfig(slice_name="joint_pos", target=tuple(rng.normal(size=7)), l1=0.2))
    ee = EndEffectorCost(EndEffectorCostConfig(l1=0.3, l2=2.0, alpha=1e-2, velocity_weight=0.5))
    return action, state, ee


def test_weighted_sum_cost_sums_expansions():
    rng = np.random.default_rng(6)
    arm = LinearArm(rng)
    batch = arm.batch(*random_xu(rng))
    action, state, ee = _costs(rng)
    total = WeightedSumCost(terms=((action, 1e-3), (state, 2.0), (ee, 0.5))).evaluate(batch)
    parts = [action.evaluate(batch), state.evaluate(batch), ee.evaluate(batch)]
    for name in ("l", "lx", "lu", "lxx", "luu", "lux"):
        expected = 1e-3 * getattr(parts[0], name) + 2.0 * getattr(parts[1], name) + 0.5 * getattr(parts[2], name)
        np.testing.assert_allclose(getattr(total, name), expected, err_msg=name)
    check_against_fd(WeightedSumCost(terms=((action, 1e-3), (state, 2.0), (ee, 0.5))), arm.batch, batch.X, batch.U)


def test_weighted_sum_cost_validation():
    with pytest.raises(ValueError, match="terms"):
        WeightedSumCost(terms=())
    with pytest.raises(ValueError, match=r"terms\[0\]"):
        WeightedSumCost(terms=((object(), 1.0),))
    action = ActionCost(ActionCostConfig(weights=(1.0,) * DU))
    with pytest.raises(ValueError, match=r"terms\[1\]\[1\]: expected a number"):
        WeightedSumCost(terms=((action, 1.0), (action, "2")))


def _quadratic_at(q: QuadraticCost, Z):
    """0.5 zᵀCz + cᵀz + const and its gradient, for Z (N, T, dX+dU)."""
    CZ = np.einsum("tij,ntj->nti", q.C, Z)
    return 0.5 * np.einsum("nti,nti->nt", Z, CZ) + np.einsum("ti,nti->nt", q.c, Z) + q.const, CZ + q.c


def test_quadratic_cost_reproduces_value_and_gradient_at_the_sample():
    rng = np.random.default_rng(7)
    arm = LinearArm(rng)
    batch = arm.batch(*random_xu(rng, N=1, T=6))
    action, state, ee = _costs(rng)
    cost = WeightedSumCost(terms=((action, 1.0), (state, 1.0), (ee, 1.0)))
    e = cost.evaluate(batch)
    q = QuadraticCost.from_expansion(e, batch.X, batch.U)
    assert q.C.shape == (6, LAYOUT.dim + DU, LAYOUT.dim + DU) and q.c.shape == (6, LAYOUT.dim + DU)
    np.testing.assert_allclose(q.C, np.swapaxes(q.C, -1, -2))
    Z = np.concatenate([batch.X, batch.U], axis=-1)
    value, grad = _quadratic_at(q, Z)
    np.testing.assert_allclose(value, e.l, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(grad, np.concatenate([e.lx, e.lu], axis=-1), rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(q.C[:, LAYOUT.dim:, :LAYOUT.dim], e.lux[0])


def test_quadratic_cost_averages_an_exactly_quadratic_cost():
    # For a quadratic cost every sample's re-centred expansion is the same quadratic,
    # so the sample average reproduces l at every sample and at any other point.
    rng = np.random.default_rng(8)
    X, U = random_xu(rng, N=3, T=5)
    cost = WeightedSumCost(terms=(
        (ActionCost(ActionCostConfig(weights=tuple(rng.uniform(0.1, 1.0, size=DU)))), 1.0),
        (StateCost(StateCostConfig(slice_name="ee_points", target=tuple(rng.normal(size=9)),
                                   weights=tuple(rng.uniform(0.5, 2.0, size=9)), ramp="quadratic")), 1.0),
    ))
    q = QuadraticCost.from_expansion(cost.evaluate(make_batch(X, U)), X, U)
    X2, U2 = random_xu(rng, N=4, T=5)
    for Xs, Us in ((X, U), (X2, U2)):
        value, _ = _quadratic_at(q, np.concatenate([Xs, Us], axis=-1))
        np.testing.assert_allclose(value, cost.evaluate(make_batch(Xs, Us)).l, rtol=1e-10, atol=1e-10)


# --- the value-only path ---------------------------------------------------------------------------

def _every_cost(rng):
    """One cost of every kind (every penalty, ramp and the velocity term), and a sum of them all."""
    action, state, ee = _costs(rng)
    costs = [action, state, ee,
             StateCost(StateCostConfig(slice_name="joint_vel", target=(0.1,) * 7, penalty="log", l1=0.4,
                                       ramp="quadratic", final_weight=3.0)),
             EndEffectorCost(EndEffectorCostConfig(point_weights=tuple(rng.uniform(0.0, 2.0, size=9)), penalty="log",
                                                   l1=1.0, ramp="final_only", final_weight=10.0)),
             StateBoundsCost(StateBoundsCostConfig(slice_name="joint_pos", lower=(-0.5,) * 7, upper=(0.5,) * 7,
                                                   margin=0.1, weight=4.0))]
    return costs + [WeightedSumCost(terms=tuple((cost, w) for cost, w in zip(costs, rng.uniform(0.1, 3.0, 6))))]


def test_value_equals_the_full_evaluation():
    """Each cost's ``value`` (and ``cost_value``) is ``evaluate(...).l``, bit for bit."""
    rng = np.random.default_rng(8)
    arm = LinearArm(rng)
    batch = arm.batch(*random_xu(rng, N=3, T=6))
    for cost in _every_cost(rng):
        expected = cost.evaluate(batch).l
        assert cost.value(batch).shape == (3, 6)
        np.testing.assert_array_equal(cost.value(batch), expected, err_msg=type(cost).__name__)
        np.testing.assert_array_equal(cost_value(cost, batch), expected)


def test_cost_value_of_a_cost_without_value_uses_its_expansion():
    rng = np.random.default_rng(9)
    batch = make_batch(*random_xu(rng))
    action = ActionCost(ActionCostConfig(weights=(2.0,) * DU))

    class ExpansionOnly:  # a user's cost with only the Cost protocol's evaluate
        def evaluate(self, samples):
            return action.evaluate(samples)

    np.testing.assert_array_equal(cost_value(ExpansionOnly(), batch), np.sum(batch.U**2, axis=-1))
    total = WeightedSumCost(terms=((ExpansionOnly(), 0.5), (action, 1.0)))
    np.testing.assert_array_equal(total.value(batch), total.evaluate(batch).l)


def test_value_checks_the_batch_as_evaluate_does():
    batch = make_batch(*random_xu(np.random.default_rng(0)))
    with pytest.raises(ValueError, match="ee_jacobians"):
        EndEffectorCost(EndEffectorCostConfig()).value(batch)
    with pytest.raises(ValueError, match="dU"):
        ActionCost(ActionCostConfig(weights=(1.0,) * 3)).value(batch)
    with pytest.raises(ValueError, match="target"):
        StateCost(StateCostConfig(slice_name="joint_pos", target=(0.0,) * 3)).value(batch)
    with pytest.raises(ValueError, match="penalty"):
        penalty_value("l3", batch.X[..., :3], np.ones(3), 1.0, 1.0, 1.0)

"""fblin_ros.identify.excitation: the seed search, and the optimized Fourier coefficients (Swevers'
criterion) within the position, velocity and effort limits, into a params file and back."""
import numpy as np
import pytest
import yaml

from conftest import needs_erd
from fblin_ros.identify.core import base_parameters
from fblin_ros.identify.excitation import design_excitation
from fblin_ros.params.manipulator import (JOINT_REFERENCE_PARAMS, excitation_parameters,
                                          joint_reference_from)
from fblin_ros.params.spec import resolve
from fblin_ros.params.validate import section_faults
from fblin_ros.paths import example_arm
from fblin_ros.plants.inertial import TorqueRegressor
from fblin_ros.plants.manipulator import ManipulatorModel
from fblin_ros.references.joint import (Excitation, ReferenceSpecError, check_within_limits,
                                        joint_reference)

pytestmark = needs_erd

LIMIT = 0.9  # design_excitation's default limit_fraction
ITERATIONS = 15  # enough to better the seed several times over, a few seconds on the UR5


def span(model: ManipulatorModel):
    """The centre and half-span test_identify's excitation_for uses: 70 % of each joint's range,
    at most ±1.2 rad."""
    lo, hi = model.limits.position_lower, model.limits.position_upper
    lo, hi = np.where(np.isfinite(lo), lo, -np.pi), np.where(np.isfinite(hi), hi, np.pi)
    return 0.5 * (lo + hi), np.minimum(0.35 * (hi - lo), 1.2)


@pytest.fixture(scope="module")
def ur5():
    model = ManipulatorModel.from_urdf(example_arm("ur5"))
    center, half = span(model)
    seed = design_excitation(model, center=center, half_span=half)
    optimized = design_excitation(model, center=center, half_span=half, optimize=True,
                                  iterations=ITERATIONS)
    return model, center, half, seed, optimized


def dense(ref: Excitation, samples: int = 2000):
    t = np.linspace(0.0, ref.period, samples, endpoint=False)
    return np.array([ref.derivatives(s)[:3] for s in t])  # (K, 3, n)


def test_optimized_conditions_the_regressor_better_than_its_seed(ur5):
    model, _, _, seed, opt = ur5
    assert opt.seed == seed.seed and opt.seed_condition == pytest.approx(seed.condition)
    assert 0 < opt.iterations <= ITERATIONS
    assert opt.condition < 0.8 * opt.seed_condition, (opt.condition, opt.seed_condition)
    # the figure is the criterion's own: recomputed here from the reference
    reg = TorqueRegressor(model, friction="viscous")
    cols = base_parameters(reg).independent
    W = np.vstack([reg(*d)[:, cols].copy() for d in dense(opt.reference, 200)])
    W /= np.linalg.norm(W, axis=0)
    sv = np.linalg.svd(W, compute_uv=False)
    assert sv[0] / sv[-1] == pytest.approx(opt.condition, rel=1e-9)


def test_optimized_stays_within_the_limits_on_a_dense_grid(ur5):
    model, center, half, _, opt = ur5
    D = dense(opt.reference)
    q, v, a = D[:, 0], D[:, 1], D[:, 2]
    vel = np.abs(v).max(axis=0) / model.limits.velocity
    tau = np.array([model.inverse_dynamics(q[k], v[k], a[k]) for k in range(len(q))])
    eff = np.abs(tau).max(axis=0) / model.limits.effort
    assert vel.max() <= LIMIT and eff.max() <= LIMIT
    assert opt.velocity_fraction == pytest.approx(vel.max())
    assert opt.effort_fraction == pytest.approx(eff.max())
    lower = np.maximum(center - half, model.limits.position_lower)
    upper = np.minimum(center + half, model.limits.position_upper)
    assert np.all(q >= lower) and np.all(q <= upper)
    # the optimizer used the range: some joint reaches near its bound (not a shrunken series)
    assert np.max(np.minimum(q.min(axis=0) - lower, upper - q.max(axis=0))) < 0.05
    check_within_limits(opt.reference, model.limits.position_lower, model.limits.position_upper,
                        model.joint_names)


def test_optimized_starts_at_rest(ur5):
    _, _, _, _, opt = ur5
    d0 = opt.reference.derivatives(0.0)
    np.testing.assert_allclose(d0[1:3], 0.0, atol=1e-12)


def test_without_optimize_the_seed_search_is_unchanged(ur5):
    """The seed search as it was before the optimizer: the regressor and the model's inverse
    dynamics at each instant of ``reference.derivatives``."""
    model, center, half, seed, _ = ur5
    reg = TorqueRegressor(model, friction="viscous")
    cols = base_parameters(reg).independent
    best = None
    for s in range(20):
        ref = Excitation.random(center=center, half_span=half, base_frequency=0.1, harmonics=5,
                                seed=s)
        vel = float(np.max(ref.peak(1) / model.limits.velocity))
        D = dense(ref, 200)
        W = np.vstack([reg(*d)[:, cols].copy() for d in D])
        tau = np.array([model.inverse_dynamics(*d) for d in D])
        eff = float(np.max(np.abs(tau).max(axis=0) / model.limits.effort))
        if vel > LIMIT or eff > LIMIT:
            continue
        W /= np.linalg.norm(W, axis=0)
        sv = np.linalg.svd(W, compute_uv=False)
        if best is None or sv[0] / sv[-1] < best[1]:
            best = (s, sv[0] / sv[-1], vel, eff)
    assert seed.seed == best[0] and seed.iterations == 0
    assert seed.condition == pytest.approx(best[1], rel=1e-9) == seed.seed_condition
    assert (seed.velocity_fraction, seed.effort_fraction) == pytest.approx(best[2:], rel=1e-9)
    np.testing.assert_array_equal(
        seed.reference.a, Excitation.random(center=center, half_span=half, seed=seed.seed).a)


def test_params_file_round_trip(ur5, tmp_path):
    """``excitation_parameters`` as a params file's ``reference:`` block (through YAML), resolved
    against the specs, builds the same reference; the computed_torque node's section takes it, and
    still refuses a misspelt name."""
    model, _, _, _, opt = ur5
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump({"reference": excitation_parameters(opt.reference)}))
    block = yaml.safe_load(path.read_text())
    ref = joint_reference_from(resolve(JOINT_REFERENCE_PARAMS, block), model.n)
    assert isinstance(ref, Excitation)
    for t in np.linspace(0.0, 12.0, 7):
        np.testing.assert_array_equal(ref.derivatives(t), opt.reference.derivatives(t))
    section = {"urdf": str(example_arm("ur5")), "natural_frequency": [20.0], "damping": [0.9],
               **block}
    assert section_faults("computed_torque", section) == []
    section["reference"] = {**block["reference"], "bb": block["reference"]["b"]}
    faults = section_faults("computed_torque", section)
    assert len(faults) == 1 and "'reference.bb'" in faults[0] and "'reference.b'" in faults[0]


def test_bad_coefficients_are_refused():
    n, L = 6, 5
    good = dict(offset=[0.1] * n, frequency=0.1, harmonics=L)
    a, b = np.zeros(n * L), np.zeros(n * L)
    ref = joint_reference("excitation", n, a=a, b=b, **good)
    assert ref.a.shape == (n, L) and np.all(ref.derivatives(3.0)[0] == 0.1)
    with pytest.raises(ReferenceSpecError, match=r"a need 6 x 5 values .*got 29"):
        joint_reference("excitation", n, a=a[:-1], b=b, **good)
    with pytest.raises(ReferenceSpecError, match=r"b need 6 x 5 values .*got 36"):
        joint_reference("excitation", n, a=a, b=np.zeros(36), **good)
    with pytest.raises(ReferenceSpecError, match="both a and b"):
        joint_reference("excitation", n, a=a, **good)
    with pytest.raises(ReferenceSpecError, match="excitation"):
        joint_reference("sinusoid", n, a=a, b=b, offset=0.0, amplitude=0.1, frequency=0.5)
    nan = a.copy()
    nan[3] = np.nan
    with pytest.raises(ReferenceSpecError, match="finite"):
        joint_reference("excitation", n, a=nan, b=b, **good)
    # through the specs: NaN is refused by the parameter itself, a wrong count by the builder
    with pytest.raises(ValueError, match="'reference.a' must be finite"):
        resolve(JOINT_REFERENCE_PARAMS, {"reference": {"a": nan.tolist()}})
    values = resolve(JOINT_REFERENCE_PARAMS, {"reference": {
        "type": "excitation", "offset": [0.0] * n, "frequency": [0.1],
        "a": a[:10].tolist(), "b": b.tolist()}})
    with pytest.raises(ReferenceSpecError, match="6 x 5 values"):
        joint_reference_from(values, n)

"""Reference kinematics of every guidance kind against finite differences, and the frames of the orbit kinds.

For each kind the sampled ``sigma_RN`` must satisfy the MRP kinematics ``sigma_dot = G(sigma) omega_RN_R``
(``G = B / 4``, ``omega_RN_R = C_RN omega_RN_N``) and ``domega_RN_N`` must be the time derivative of
``omega_RN_N``, both by central differences (step h = 1e-4 s: truncation ~h^2 |d^3|, far below a wrong sign,
a missing factor or a wrong frame, which are off by the size of the signal).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from flexsat import attitude as att
from flexsat.config import load_builtin, loads_scenario
from flexsat.guidance import ReferenceSamples, build_reference, reference_attitude
from flexsat.guidance.orbit import MU_EARTH, R_EARTH, CircularOrbit
from flexsat.guidance.reference import mrp_compose

H = 1e-4
#: finite-difference tolerance relative to the signal's scale (central differences, h = 1e-4 s)
FD_RTOL = 1e-6


def _scn(text: str):
    return loads_scenario('base = "S0"\n' + text)


KINDS = {
    "regulate": "",
    "inertial": '[reference]\nkind = "inertial"\ntarget = [40.0, -10.0, 120.0]\n',
    "inertial_quaternion": '[reference]\nkind = "inertial"\nattitude_kind = "quaternion"\n'
                           "target = [0.5, 0.5, -0.5, 0.5]\n",
    "spin": '[reference]\nkind = "spin"\ntarget = [10.0, 20.0, 30.0]\nomega_RN_N = [0.01, -0.02, 0.03]\n',
    "nadir": '[reference]\nkind = "nadir"\n[environment.orbit]\ni_deg = 97.4\nraan_deg = 30.0\nf0_deg = 10.0\n',
    "hill": '[reference]\nkind = "hill"\n[environment.orbit]\na = 7078137.0\ni_deg = 51.6\nraan_deg = -40.0\n',
    "slew": '[reference]\nkind = "slew"\ntarget = [-20.0, 35.0, 60.0]\nt_start = 3.0\n',
    "slew_versine_zvd": '[reference]\nkind = "slew"\ntarget = [-20.0, 35.0, 60.0]\nprofile = "versine"\n'
                        'shaper = "zvd"\n',
    "schedule_slew": '[reference]\nkind = "schedule"\ntimes = [5.0, 60.0, 120.0]\n'
                     "targets = [[0.0, 0.0, 0.0], [30.0, 0.0, 0.0], [30.0, 0.0, 40.0]]\n"
                     '[sim]\nt_final = 180.0\n',
    "schedule_step": '[reference]\nkind = "schedule"\ntransition = "step"\ntimes = [0.0, 20.0]\n'
                     "targets = [[10.0, 0.0, 0.0], [0.0, 10.0, 0.0]]\n",
}


def _grid(ref, t_end=150.0):
    t = np.linspace(0.05, t_end, 1201)
    if ref.kind == "schedule" and ref.transition == "step":
        t = t[np.min(np.abs(t[:, None] - ref.times[None, :]), axis=1) > 10 * H]  # away from the steps
    return t


def _scale(a):
    return max(float(np.max(np.abs(a))), 1e-300)


@pytest.mark.parametrize("name", sorted(KINDS))
def test_reference_kinematics_match_finite_differences(name):
    ref = build_reference(_scn(KINDS[name]))
    t = _grid(ref)
    s, sp, sm = ref.sample(t), ref.sample(t + H), ref.sample(t - H)
    assert isinstance(s, ReferenceSamples)
    assert s.sigma_RN.shape == s.omega_RN_N.shape == s.domega_RN_N.shape == (t.size, 3)
    assert np.all(np.linalg.norm(s.sigma_RN, axis=1) <= 1.0 + 1e-15)
    # avoid the instants where the short set switches (sigma jumps to its shadow)
    smooth = np.linalg.norm(sp.sigma_RN - sm.sigma_RN, axis=1) < 0.1
    dsig = (sp.sigma_RN - sm.sigma_RN) / (2 * H)
    pred = np.array([att.mrp_G(si) @ (att.mrp_to_dcm(si) @ wi) for si, wi in zip(s.sigma_RN, s.omega_RN_N)])
    scale = max(_scale(pred), 1e-12)
    assert np.max(np.abs(dsig - pred)[smooth]) <= FD_RTOL * scale + 1e-12, name
    dw = (sp.omega_RN_N - sm.omega_RN_N) / (2 * H)
    assert np.max(np.abs(dw - s.domega_RN_N)) <= FD_RTOL * max(_scale(s.domega_RN_N), _scale(s.omega_RN_N)) + 1e-14


def test_regulate_is_exact_zeros():
    ref = build_reference(load_builtin("S2"))
    assert ref.kind == "regulate" and ref.describe() == {"kind": "regulate"}
    s = ref.sample(np.linspace(0.0, 100.0, 11))
    for a in s:
        assert a.shape == (11, 3) and not np.any(a)


def test_inertial_target_is_the_same_attitude_in_every_form():
    e321 = np.array([40.0, -10.0, 120.0])
    sig = reference_attitude("euler321_deg", e321)
    q = att.mrp_to_quat(sig)
    by_kind = {"mrp": sig, "quaternion": q, "euler321_deg": e321}
    for kind, a in by_kind.items():
        ref = build_reference(_scn(f'[reference]\nkind = "inertial"\nattitude_kind = "{kind}"\n'
                                   f"target = {list(map(float, a))}\n"))
        C = att.mrp_to_dcm(ref.at(17.0).sigma_RN)
        np.testing.assert_allclose(C, att.euler321_to_dcm(*np.deg2rad(e321)), atol=1e-12)
        assert not np.any(ref.at(17.0).omega_RN_N)
    # an MRP target in its long set is the same attitude, returned in the short set
    ref = build_reference(_scn('[reference]\nkind = "inertial"\nattitude_kind = "mrp"\n'
                               f"target = {list(map(float, att.mrp_shadow(sig)))}\n"))
    np.testing.assert_allclose(ref.at(0.0).sigma_RN, sig, atol=1e-14)


def test_mrp_compose_is_the_dcm_product():
    rng = np.random.default_rng(3)
    a = rng.normal(size=(200, 3)) * 0.7
    b = rng.normal(size=(200, 3)) * 0.7
    c = mrp_compose(a, b)
    for ai, bi, ci in zip(a, b, c):
        np.testing.assert_allclose(att.mrp_to_dcm(ci), att.mrp_to_dcm(bi) @ att.mrp_to_dcm(ai), atol=1e-12)
    assert np.all(np.linalg.norm(c, axis=1) <= 1.0 + 1e-15)


def test_spin_turns_at_the_constant_rate_about_its_inertial_axis():
    ref = build_reference(_scn(KINDS["spin"]))
    w = np.array([0.01, -0.02, 0.03])
    t = np.linspace(0.0, 400.0, 9)
    s = ref.sample(t)
    np.testing.assert_allclose(s.omega_RN_N, np.tile(w, (t.size, 1)), rtol=0, atol=1e-17)
    C0 = att.mrp_to_dcm(s.sigma_RN[0])
    for ti, si in zip(t, s.sigma_RN):
        # C_RN(t) = C_R0N exp(-[w x] t): the rotation from R0 to R is |w| t about w
        rel = att.mrp_to_dcm(si) @ C0.T
        ang = math.acos(np.clip((np.trace(rel) - 1) / 2, -1, 1))
        assert abs(ang - min(np.linalg.norm(w) * ti % (2 * math.pi), 2 * math.pi - np.linalg.norm(w) * ti %
                                 (2 * math.pi))) < 1e-9


@pytest.mark.parametrize("frame", ["nadir", "hill"])
def test_orbit_reference_turns_at_the_orbit_rate_about_the_orbit_normal(frame):
    scn = _scn(KINDS[frame])
    ref = build_reference(scn)
    o = scn.environment.orbit  # the run's one orbit (docs/guidance.md)
    orbit = CircularOrbit.from_altitude(o.a - R_EARTH, o.i_deg, o.raan_deg, o.argp_deg + o.f0_deg)
    n = math.sqrt(MU_EARTH / o.a ** 3)
    t = np.linspace(0.0, orbit.period, 37)
    s = ref.sample(t)
    rN, vN = orbit.state(t)
    o3 = np.cross(rN, vN)
    o3 /= np.linalg.norm(o3, axis=1, keepdims=True)
    np.testing.assert_allclose(s.omega_RN_N, n * o3, rtol=0, atol=1e-12 * n)
    assert not np.any(s.domega_RN_N)
    # sigma_RN is the frame built directly from r and v
    C_direct = ref.dcm(t)
    for si, Ci in zip(s.sigma_RN, C_direct):
        np.testing.assert_allclose(att.mrp_to_dcm(si), Ci, atol=1e-9)
    if frame == "nadir":  # the body z-axis of the reference points at the Earth's centre
        z_N = np.array([att.mrp_to_dcm(si).T @ np.array([0.0, 0.0, 1.0]) for si in s.sigma_RN])
        np.testing.assert_allclose(z_N, -rN / np.linalg.norm(rN, axis=1, keepdims=True), atol=1e-9)
    assert ref.describe()["period_s"] == pytest.approx(2 * math.pi / n, rel=1e-12)


def test_500_km_orbit_rate_and_period():
    o = CircularOrbit.from_altitude(500e3, 45.0, 0.0, 0.0)
    assert o.n == pytest.approx(1.107e-3, rel=1e-3)  # docs/guidance.md; the paper's omega0 = 0.0011 rad/s
    assert o.period == pytest.approx(5677.0, abs=1.0)


def test_planned_slew_goes_rest_to_rest_from_the_initial_attitude_to_the_target():
    scn = _scn(KINDS["slew"])
    ref = build_reference(scn)
    plan = ref.plan
    target = reference_attitude("euler321_deg", [-20.0, 35.0, 60.0])
    s = ref.sample(np.array([0.0, plan.t_start, plan.t_end, plan.t_end + 50.0]))
    np.testing.assert_allclose(s.sigma_RN[0], scn.initial.sigma_BN, atol=1e-14)
    np.testing.assert_allclose(s.sigma_RN[1], scn.initial.sigma_BN, atol=1e-14)
    np.testing.assert_allclose(att.mrp_to_dcm(s.sigma_RN[2]), att.mrp_to_dcm(target), atol=1e-12)
    np.testing.assert_allclose(s.sigma_RN[3], s.sigma_RN[2], atol=0)
    assert not np.any(s.omega_RN_N[[0, 1, 2, 3]]) and not np.any(s.domega_RN_N[[0, 2, 3]])
    # eigen-axis: the rate stays along one axis fixed in N, within the rate limit
    t = np.linspace(plan.t_start, plan.t_end, 2001)
    w = ref.sample(t).omega_RN_N
    assert np.max(np.linalg.norm(np.cross(w, plan.axis_N), axis=1)) <= 1e-15
    assert np.max(np.linalg.norm(w, axis=1)) <= scn.reference.rate_limit * (1 + 1e-12)
    d = ref.describe()
    assert d["duration"] == pytest.approx(plan.duration) and d["authority_margin"] == 0.25
    assert d["assumed_authority_Nm"] > 0 and d["lower_bound_nominal_s"] < d["duration"]


def test_planned_slew_uses_exactly_the_authority_margin_of_the_nominal_box():
    scn = _scn('[reference]\nkind = "slew"\ntarget = [-20.0, 35.0, 60.0]\nrate_limit = inf\n')
    ref = build_reference(scn)
    t = np.linspace(0.0, ref.plan.duration, 4001)
    s = ref.sample(t)
    J, G = scn.spacecraft.J_s, scn.wheels.axes
    # body-frame acceleration along the slew (B = R): C_RN domega_RN_N; motor torques -G^+ J_s alpha
    tau = np.array([np.linalg.pinv(G) @ (J @ (att.mrp_to_dcm(si) @ ai)) for si, ai in zip(s.sigma_RN, s.domega_RN_N)])
    peak = float(np.max(np.abs(tau))) / scn.wheels.tau_max
    assert peak == pytest.approx(scn.reference.authority_margin, rel=1e-6)
    assert ref.plan.limited_by == "torque"


def test_schedule_holds_each_target_between_its_slews():
    scn = _scn(KINDS["schedule_slew"])
    ref = build_reference(scn)
    legs = ref.legs
    assert [leg.plan.t_start for leg in legs] == [5.0, 60.0, 120.0]
    assert all(leg.plan.t_end <= nxt for leg, nxt in zip(legs, [60.0, 120.0]))
    for leg, row in zip(legs, scn.reference.targets):
        s = ref.at(leg.plan.t_end + 1e-6)
        np.testing.assert_allclose(att.mrp_to_dcm(s.sigma_RN), att.mrp_to_dcm(reference_attitude("euler321_deg", row)),
                                   atol=1e-9)
    np.testing.assert_allclose(ref.at(2.0).sigma_RN, scn.initial.sigma_BN, atol=1e-14)
    d = ref.describe()
    assert d["kind"] == "schedule" and len(d["legs"]) == 3 and d["legs"][1]["kind"] == "slew"


def test_schedule_step_switches_at_the_times():
    ref = build_reference(_scn(KINDS["schedule_step"]))
    a, b = ref.sample(np.array([19.999, 20.0])).sigma_RN
    np.testing.assert_allclose(a, reference_attitude("euler321_deg", [10.0, 0.0, 0.0]), atol=1e-15)
    np.testing.assert_allclose(b, reference_attitude("euler321_deg", [0.0, 10.0, 0.0]), atol=1e-15)


def test_reference_reads_only_nominal_data():
    """Faults, truth uncertainty and the disturbance do not change the reference."""
    scn = _scn(KINDS["slew_versine_zvd"])
    other = scn.replace(faults=dataclasses.replace(scn.faults, effectiveness=np.array([0.4, 0.5, 0.6])),
                        uncertainty=dataclasses.replace(scn.uncertainty, inertia_scale=1.3,
                                                        omega_f_scale=np.array([0.8, 1.2, 1.1])))
    t = np.linspace(0.0, 80.0, 50)
    for x, y in zip(build_reference(scn).sample(t), build_reference(other).sample(t)):
        assert np.array_equal(x, y)


def test_mrp_subtract_rows_is_the_attitude_error():
    from flexsat.guidance.reference import mrp_subtract_rows

    rng = np.random.default_rng(5)
    a, b = rng.normal(size=(100, 3)), rng.normal(size=(100, 3)) * 0.5
    d = mrp_subtract_rows(a, b)
    for ai, bi, di in zip(a, b, d):
        np.testing.assert_allclose(di, att.mrp_subtract(ai, bi), atol=1e-12)


def test_a_long_spin_stays_finite_and_exact_after_many_turns():
    ref = build_reference(_scn(KINDS["spin"]))
    w = np.array([0.01, -0.02, 0.03])
    period = 2 * math.pi / np.linalg.norm(w)
    t = np.array([period, 2 * period, 1000.5 * period, 1e5])
    s = ref.sample(t)
    assert np.all(np.isfinite(s.sigma_RN)) and np.all(np.linalg.norm(s.sigma_RN, axis=1) <= 1.0 + 1e-15)
    C0 = att.mrp_to_dcm(ref.at(0.0).sigma_RN)
    for ti, si in zip(t, s.sigma_RN):
        a = np.linalg.norm(w) * ti
        e = w / np.linalg.norm(w)
        Ce = math.cos(a) * np.eye(3) + (1 - math.cos(a)) * np.outer(e, e) - math.sin(a) * att.skew(e)
        np.testing.assert_allclose(att.mrp_to_dcm(si), C0 @ Ce, atol=1e-9)

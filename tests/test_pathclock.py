"""Path clock and its ramp rule (woodctl.bus.motion.pathclock): limits over whole ramps, exactly.

Every run is checked two ways, independently of the clock's own (interval) bounds:

* continuous time: within each cycle tau(t) is the cubic the clock integrates (r piecewise
  quadratic); q(tau(t)) is composed into one polynomial per cycle and piece, and the maxima of
  its first three time derivatives come from polynomial roots (``poly_abs_max``);
* the sampled sequence the drive sees, plan(tau_k): first, second and third differences against
  v_max dt, a_max dt^2 and the jerk limit dt^3.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from woodctl.bus.motion.pathclock import DEFAULT_JERK_PER_ACC, MAX_OVERRIDE, RAMP_JERK_FLOOR, PathClock, PathSampler
from woodctl.errors import TaskError, UsageError, VerificationError
from woodctl.planner import plan_from_times
from woodctl.spline import Peaks353, PiecewisePolynomial, poly_abs_max
from woodctl.task import Joint, Task
from woodctl.trajectory import JointLimits, Plan

DT = 0.002
#: Numerical tolerance of the exact checker (polynomial composition and roots), relative.
CHECK_TOL = 1e-7


# ---------------------------------------------------------------------------------------- the exact check
def _mul(a, b):
    out = np.zeros(a.shape[:-1] + (a.shape[-1] + b.shape[-1] - 1,))
    for i in range(a.shape[-1]):
        out[..., i : i + b.shape[-1]] += a[..., i : i + 1] * b
    return out


def _cross(c, level):
    """x in [0, 1] where the increasing cubic c0 + c1 x + c2 x^2 + c3 x^3 reaches ``level`` (bisection)."""
    lo, hi = 0.0, 1.0
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if ((c[3] * mid + c[2]) * mid + c[1]) * mid + c[0] < level:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def exact_peaks(pp, dt, taus, rates, rate_dots):
    """Largest |v|, |a|, |j| per joint of q(tau(t)) over all cycles, shape (J, 3).

    Cycle k: tau(t_k + x dt) = tau_k + r_k dt x + u_k dt^2 x^2 / 2 + w_k dt^3 x^3 / 6 with
    w_k = (u_{k+1} - u_k) / dt; split at the plan's breaks (and its end, after which it holds).
    """
    taus, rates, rate_dots = (np.asarray(x, float) for x in (taus, rates, rate_dots))
    w = np.diff(rate_dots) / dt
    cub = np.stack([taus[:-1], rates[:-1] * dt, rate_dots[:-1] * dt**2 / 2, w * dt**3 / 6], -1)
    br = pp.breaks
    segs = []
    for k in range(len(cub)):
        t_lo, t_hi = taus[k], min(taus[k + 1], br[-1])
        if t_lo >= br[-1] or t_hi <= t_lo:
            continue
        m0 = int(np.clip(np.searchsorted(br, t_lo, side="right") - 1, 0, br.size - 2))
        m1 = int(np.clip(np.searchsorted(br, t_hi, side="left") - 1, m0, br.size - 2))
        xs = [0.0] + [_cross(cub[k], br[m]) for m in range(m0 + 1, m1 + 1)]
        end = np.polyval(cub[k][::-1], 1.0)
        xs.append(_cross(cub[k], br[-1]) if end > br[-1] else 1.0)
        segs += [(k, xs[i], xs[i + 1], m) for i, m in enumerate(range(m0, m1 + 1)) if xs[i + 1] > xs[i]]
    k, xl, xh, m = (np.array(v) for v in zip(*segs, strict=True))
    L = xh - xl
    sig = np.zeros((len(k), 4))  # tau(xl + L y) - break, y in [0, 1]
    for i in range(4):
        for p in range(i + 1):
            sig[:, p] += cub[k, i] * math.comb(i, p) * xl ** (i - p) * L**p
    sig[:, 0] -= br[m]
    out = np.zeros((pp.n_joints, 3))
    for j in range(pp.n_joints):
        a = pp.coeffs[j, m, :]
        poly = a[:, -1:].copy()
        for i in range(a.shape[1] - 2, -1, -1):
            poly = _mul(poly, sig)
            poly[:, 0] += a[:, i]
        d = poly
        for n in range(3):
            d = d[:, 1:] * np.arange(1, d.shape[1]) if d.shape[1] > 1 else np.zeros((len(k), 1))
            out[j, n] = (poly_abs_max(d, np.ones(len(k))) / (dt * L) ** (n + 1)).max()
    return out


def sampled_peaks(pp, dt, taus):
    """Largest |first, second, third difference| / dt^n of plan(tau_k) per joint, shape (J, 3), and max |q|."""
    q = pp(np.asarray(taus))
    out = np.stack([np.abs(np.diff(q, n, axis=0)).max(axis=0) / dt**n for n in (1, 2, 3)], axis=-1)
    return out, float(np.abs(q).max())


def assert_within(plan, clock, run, dt=DT):
    """The run's exact continuous-time peaks and its sampled differences are within the clock's limits."""
    taus, rates, dots = run["tau"], run["rate"], run["dot"]
    lim = np.array([[j.v_max, j.a_max, jl] for j, jl in zip(clock.limits, clock.jerk_limits, strict=True)])
    pk = exact_peaks(plan.pp, dt, taus, rates, dots)
    assert np.all(pk <= lim * (1 + CHECK_TOL)), f"continuous-time peaks / limits:\n{pk / lim}"
    sp, qmax = sampled_peaks(plan.pp, dt, taus)
    rounding = 16 * np.finfo(float).eps * max(qmax, 1.0) / dt ** np.arange(1, 4)
    assert np.all(sp <= lim * (1 + CHECK_TOL) + rounding), f"sampled peaks / limits:\n{sp / lim}"
    assert np.all(np.diff(taus) >= 0.0), "tau must be monotone"
    return pk / lim


# ---------------------------------------------------------------------------------------- plans
def plan_353(seed):
    """A 3-5-3 plan of a random 4-joint task, timed exactly onto its limits (scaling law)."""
    rng = np.random.default_rng(seed)
    J = 4
    wp = rng.uniform(-1.0, 1.0, (4, J))
    v = rng.uniform(0.3, 2.0, J)
    a = rng.uniform(0.5, 3.0, J)
    joints = tuple(
        Joint(f"J{i + 1}", "prismatic", 0.0, 0.0, 0.0, 0.0, (-5.0, 5.0), float(v[i]), float(a[i])) for i in range(J)
    )
    task = Task("random", joints, wp)
    t = rng.uniform(1.0, 4.0, 3)
    t = t * Peaks353(wp, v, a).scale(t)
    return plan_from_times(task, t), task


def plan_cubic(jerks, durations, q0=None, jerk_factor=None, name="cubic"):
    """Piecewise cubic from piecewise-constant jerks (J, n) over ``durations`` (n,), limits at its exact peaks.

    ``jerk_factor`` None: no j_max (default jerk limit); else j_max = factor * the plan's jerk peak.
    """
    jerks = np.atleast_2d(np.asarray(jerks, float))
    J, n = jerks.shape
    h = np.asarray(durations, float)
    c = np.zeros((J, n, 4))
    q = np.zeros(J) if q0 is None else np.asarray(q0, float)
    v = np.zeros(J)
    acc = np.zeros(J)
    for i in range(n):
        c[:, i] = np.stack([q, v, acc / 2, jerks[:, i] / 6], -1)
        q = q + v * h[i] + acc * h[i] ** 2 / 2 + jerks[:, i] * h[i] ** 3 / 6
        v = v + acc * h[i] + jerks[:, i] * h[i] ** 2 / 2
        acc = acc + jerks[:, i] * h[i]
    br = np.concatenate([[0.0], np.cumsum(h)])
    pp = PiecewisePolynomial(br, c)
    pk = pp.peaks(3)
    joints = tuple(
        JointLimits(
            f"{name}{i + 1}",
            float(pk[i, 0]),
            float(pk[i, 1]),
            None if jerk_factor is None else float(jerk_factor * pk[i, 2]),
            None,
            "m",
        )
        for i in range(J)
    )
    ends = pp(br[[0, -1]])
    return Plan(pp, joints, ends, br[[0, -1]])


def double_s(rng, J=3, jerk_factor=None):
    """Rest-to-rest double-S profiles (jerk +-1, a plateau, a cruise) per joint, scaled per joint."""
    t1, t2, t3 = rng.uniform(0.2, 0.6), rng.uniform(0.1, 0.8), rng.uniform(0.1, 1.0)
    shape = np.array([1, 0, -1, 0, -1, 0, 1], float)
    d = rng.uniform(0.3, 2.0, J) * rng.choice([-1.0, 1.0], J)
    return plan_cubic(d[:, None] * shape, [t1, t2, t1, t3, t1, t2, t1], jerk_factor=jerk_factor, name="S")


def random_jerk_plan(rng, J=3, n=12, jerk_factor=None):
    """Random piecewise-constant jerks on n random intervals, projected onto rest-to-rest (v = a = 0 at the end)."""
    h = rng.uniform(0.1, 0.5, n)
    T = h.sum()
    ends = np.cumsum(h)
    starts = ends - h
    # a(T) = sum j_i h_i ; v(T) = sum j_i (h_i^2 / 2 + h_i (T - end_i))
    C = np.stack([h, h**2 / 2 + h * (T - ends)])
    jerks = rng.normal(0.0, 1.0, (J, n))
    jerks -= (jerks @ np.linalg.pinv(C)) @ C
    del starts
    return plan_cubic(jerks, h, jerk_factor=jerk_factor, name="R")


# ---------------------------------------------------------------------------------------- runs
def run_clock(clock, events=None, script=(), max_cycles=400_000):
    """Step ``clock`` to the end (or standstill after a stop).

    ``events`` maps a cycle index to a callable; ``script`` is a sequence of (wait, state, callable):
    each in turn runs ``wait`` cycles after the clock first shows ``state`` (None: after the previous one).
    """
    events = dict(events or {})
    script = list(script)
    taus, rates, dots, states = [clock.tau], [clock.rate], [clock.rate_dot], [clock.state]
    k, since = 0, None
    while not clock.done and k < max_cycles:
        if k in events:
            events[k](clock)
        if script:
            wait, state, action = script[0]
            if since is None and (state is None or clock.state == state):
                since = 0
            if since is not None:
                if since >= wait:
                    action(clock)
                    script.pop(0)
                    since = None
                else:
                    since += 1
        clock.step()
        taus.append(clock.tau)
        rates.append(clock.rate)
        dots.append(clock.rate_dot)
        states.append(clock.state)
        k += 1
        if clock.state == "stopped":
            break
    return {"tau": np.array(taus), "rate": np.array(rates), "dot": np.array(dots), "state": states}


def random_script(rng, n):
    """A random operator session over a plan of about n cycles: hold, resume, override down and up, maybe stop."""
    low = float(rng.uniform(0.2, 0.9))
    script = [
        (int(rng.uniform(0.05, 0.4) * n), None, PathClock.hold),
        (int(rng.integers(1, 300)), "held", PathClock.resume),
        (int(rng.integers(50, 400)), None, lambda c: c.set_override(low)),
        (int(rng.integers(100, 600)), None, lambda c: c.set_override(MAX_OVERRIDE)),
    ]
    if rng.random() < 0.5:
        script.append((int(rng.integers(100, 800)), None, PathClock.stop))
    return script


def check_session(plan, task_limits, seed):
    rng = np.random.default_rng(seed)
    clock = PathClock(plan, DT, task_limits, stop_bound=False)
    run = run_clock(clock, script=random_script(rng, int(plan.total_time / DT)))
    ratios = assert_within(plan, clock, run)
    st = run["state"]
    held = [i for i, s in enumerate(st) if s == "held"]
    assert held, "the hold reaches standstill"
    k_resume = held[-1]
    assert held == list(range(held[0], k_resume + 1))
    tau_held = run["tau"][held[0]]
    assert np.all(run["tau"][held[0] : k_resume + 1] == tau_held), "tau stays while held"
    assert run["tau"][k_resume + 2] > tau_held, "resume continues from the held tau"
    assert st[-1] in ("done", "stopped")
    return ratios


@pytest.mark.parametrize("seed", range(6))
def test_random_353_sessions_stay_within_the_limits(seed):
    plan, task = plan_353(seed)
    assert plan.verify(task).ratios[:, :2].max() == pytest.approx(1.0, abs=1e-9)  # the plan sits on a limit
    check_session(plan, plan.limits_for(task), seed)


@pytest.mark.parametrize(
    "kind,jerk_factor",
    [("double-s", None), ("double-s", 1.0), ("double-s", 3.0), ("random", None), ("random", 1.0), ("random", 2.0)],
)
def test_jerk_like_cubic_sessions_stay_within_the_limits(kind, jerk_factor):
    rng = np.random.default_rng(hash((kind, jerk_factor)) % 2**32)
    make = double_s if kind == "double-s" else random_jerk_plan
    plan = make(rng, jerk_factor=jerk_factor)
    check_session(plan, None, int(rng.integers(1 << 30)))


def test_jerk_limits_used_and_reported():
    rng = np.random.default_rng(3)
    for factor, raised in ((None, False), (1.0, True), (3.0, False)):
        plan = double_s(rng, jerk_factor=factor)
        c = PathClock(plan, DT, stop_bound=False)
        pk = plan.pp.peaks(3)
        for j, jt in enumerate(plan.joints):
            base = DEFAULT_JERK_PER_ACC * jt.a_max if jt.j_max is None else jt.j_max
            assert c.jerk_limits[j] == pytest.approx(max(base, pk[j, 2] + RAMP_JERK_FLOOR * jt.a_max))
            assert c.jerk_raised[j] == (c.jerk_limits[j] > base)
        if factor is not None:
            assert any(c.jerk_raised) == raised


def test_constant_rate_is_the_plan_scaled():
    plan, task = plan_353(11)
    c = PathClock(plan, DT, plan.limits_for(task), override=0.5, stop_bound=False)
    run = run_clock(c)
    k = np.arange(len(run["tau"]))
    np.testing.assert_allclose(run["tau"][:-1], 0.5 * DT * k[:-1], rtol=0, atol=1e-9)
    assert set(run["state"][:-1]) == {"running"} and run["state"][-1] == "done"
    assert len(k) - 1 == math.ceil(plan.total_time / (0.5 * DT) - 1e-9)


def test_sampler_is_the_plan_at_tau():
    plan, _ = plan_353(4)
    cpu = [1e6, 2e5, 166886.05, 3.3e4]
    s = PathSampler(plan, cpu)
    taus = np.concatenate([np.random.default_rng(0).uniform(-1, plan.total_time + 1, 500), plan.breaks])
    q = plan.pp(taus)
    for tau, row in zip(taus, q, strict=True):
        assert s.positions(float(tau)) == list(row)  # the same Horner steps: bit for bit
        out = [0] * 4
        assert s.counts(float(tau), out) is out
        assert out == [int(x) for x in np.rint(row * np.array(cpu))]
    with pytest.raises(TaskError, match=r"counts_per_unit\[0\].*int32"):
        PathSampler(plan, [1e12, 1, 1, 1])
    with pytest.raises(TaskError, match="4 values"):
        PathSampler(plan, [1.0])


def test_constant_velocity_hold_against_the_closed_form():
    """q = c tau: a = c r', j = c r''; the hold is an S-curve in r with |r'| <= A/c, |r''| <= J/c (closed form)."""
    c_, A, Jm, T = 0.5, 0.8, 6.0, 4.0
    pp = PiecewisePolynomial(np.array([0.0, T]), np.array([[[0.0, c_, 0.0, 0.0]]]))
    plan = Plan(pp, (JointLimits("L", c_, A, Jm, None, "m"),), pp(np.array([0.0, T])), np.array([0.0, T]))
    clock = PathClock(plan, DT, stop_bound=False)
    assert clock.jerk_limits == (Jm,) and clock.brake_jerk == pytest.approx(Jm / (2 * c_))
    k0 = 500
    run = run_clock(clock, {k0: PathClock.hold})
    st = run["state"]
    k_held = st.index("held")
    duration = (k_held - k0) * DT
    U = A / c_
    optimum = A / Jm + c_ / A  # symmetric S-curve, both jerks at J/c
    this_rule = 1.5 * A / Jm + c_ / A  # braking phase at J/(2c): the fallback's jerk
    assert optimum - DT <= duration <= this_rule + 4 * DT
    assert duration == pytest.approx(this_rule, rel=0.02)
    u = run["dot"][k0:k_held]
    assert -u.min() == pytest.approx(U, rel=0.01)  # the ramp uses the whole acceleration budget
    assert np.all(-u <= U * (1 + 1e-9))
    assert_within(plan, clock, {k: v[: k_held + 1] for k, v in run.items() if k != "state"})


def quintic_plan(d=1.0, T=8.0):
    c = np.array([[[0.0, 0.0, 0.0, 10 * d / T**3, -15 * d / T**4, 6 * d / T**5]]])
    pp = PiecewisePolynomial(np.array([0.0, T]), c)
    lim = JointLimits("Q", 1.875 * d / T, 10 / math.sqrt(3) * d / T**2, None, None, "m")
    return Plan(pp, (lim,), pp(np.array([0.0, T])), np.array([0.0, T]))


def test_quintic_override_is_capped_at_the_known_peaks():
    T = 8.0
    plan = quintic_plan(T=T)
    clock = PathClock(plan, DT, override=MAX_OVERRIDE, stop_bound=False)
    run = run_clock(clock)
    assert_within(plan, clock, run)
    tau, r = run["tau"], run["rate"]
    mid = np.argmin(np.abs(tau - T / 2))  # the velocity peak: r q' <= v_max = q'(T/2) forces r <= 1
    assert r[mid] <= 1.0 + 1e-6
    assert r.max() == pytest.approx(MAX_OVERRIDE)  # and where the plan is slow the override is used
    elapsed = (len(tau) - 1) * DT
    assert T / MAX_OVERRIDE < elapsed < T


def test_quintic_stop_is_blocked_where_the_plan_brakes_at_a_max():
    """At the braking peak (q'' = -a_max, q' > 0) a = -a r^2 + q' r' >= -a_max needs r' >= 0 at r = 1: no
    deceleration until the peak is passed; at the accelerating peak decelerating lowers |a|: at once."""
    T = 8.0
    plan = quintic_plan(T=T)
    rate = {}
    bound = PathClock(plan, DT).stop_bound_s
    for name, t0 in (("accelerating", T * (0.5 - math.sqrt(3) / 6)), ("braking", T * (0.5 + math.sqrt(3) / 6))):
        c = PathClock(plan, DT, stop_bound=False)
        c.tau = t0
        c.stop()
        c.step()
        if name == "braking":
            assert c.rate_dot >= -1e-6 and c.rate >= 1 - 1e-9
        else:
            assert c.rate_dot < -0.01
        rates = [c.rate]
        while c.state != "stopped":
            c.step()
            rates.append(c.rate)
        rate[name] = rates[100]
        assert c.stop_duration_s <= bound
    assert rate["braking"] > 0.99 and rate["accelerating"] < 0.95  # 0.2 s after the stop


@pytest.mark.parametrize("which", ["353", "double-s"])
def test_stop_finishes_within_its_bound_from_random_states(which):
    rng = np.random.default_rng(7)
    plan, limits = (plan_353(2)[0], None) if which == "353" else (double_s(rng), None)
    clock = PathClock(plan, DT, limits)
    bound = clock.stop_bound_s
    n = int(plan.total_time / DT)
    worst = 0.0
    for _ in range(10):
        c = PathClock(plan, DT, limits, stop_bound=False)
        k_stop = int(rng.integers(1, n))
        events = {k_stop: PathClock.stop}
        if rng.random() < 0.5:  # mid-ramp: after an override change
            events[max(0, k_stop - int(rng.integers(1, 200)))] = lambda cl: cl.set_override(
                float(rng.choice([0.3, MAX_OVERRIDE]))
            )
        run = run_clock(c, events)
        if c.stop_duration_s is None:
            continue  # the plan ended first
        worst = max(worst, c.stop_duration_s)
        assert c.stop_duration_s <= bound
        assert_within(plan, c, {k: v[max(0, k_stop - 3) :] for k, v in run.items() if k != "state"})
    assert worst > 0.0


def test_fallback_stays_inside_the_box_it_is_certified_with():
    """The fallback run as state feedback from random states: its duration, r, r' and r'' within the box bounds."""
    plan, task = plan_353(5)
    c = PathClock(plan, DT, plan.limits_for(task), stop_bound=False)
    dt, wb, ud = DT, c.brake_jerk, c.descent_rate
    rng = np.random.default_rng(1)
    for _ in range(300):
        r1, u0 = float(rng.uniform(0.0, MAX_OVERRIDE)), float(rng.uniform(-3, 3))
        au = abs(u0)
        nb = math.ceil(au / (wb * dt)) if au else 0
        db = dt * (0.5 * au + (nb - 1) * au - 0.5 * wb * dt * nb * (nb - 1)) if nb else 0.0
        top = r1 + db if u0 > 0 else r1
        if u0 < 0 and r1 - db < 0:
            continue  # never certified (r would go negative)
        span = dt * (2 + nb)
        lo_r = r1 - db if u0 < 0 else r1
        if top > 1 + 1e-12:
            span += (top - 1) / ud + ud / wb + 3 * dt
            lo_r = min(lo_r, 1 - wb * dt * dt)
        r, u, t = r1, u0, 0.0
        while not (u == 0.0 and r <= 1.0 + 1e-12):
            un = c._fallback(r, u)
            w = (un - u) / dt
            assert -wb * (1 + 1e-9) <= w <= wb * (1 + 1e-9)
            assert min(u0, 0.0, -ud) - 1e-12 <= un <= max(u0, 0.0) + 1e-12
            r += 0.5 * dt * (u + un)
            u = un
            t += dt
            assert lo_r - 1e-12 <= r <= max(top, r1) + 1e-12
            assert t <= span + 1e-12
        assert r >= 0.0


def test_commands_states_and_bad_input():
    plan, task = plan_353(8)
    lim = plan.limits_for(task)
    c = PathClock(plan, DT, lim)
    assert c.state == "running" and c.tau == 0.0 and c.rate == 1.0
    assert not c.resume()  # not held
    for _ in range(300):
        c.step()
    assert c.hold() and c.state == "ramping"
    while c.state != "held":
        c.step()
    assert c.rate == 0.0 and c.rate_dot == 0.0
    c.set_override(0.7)  # remembered, applied on resume
    assert c.state == "held" and c.override == 0.7
    assert c.resume()
    while c.state != "running":
        c.step()
    assert c.rate == 0.7
    bound = c.stop()
    assert bound == c.stop_bound_s > 0 and c.state == "stopping"
    assert not c.hold() and not c.resume()
    c.set_override(1.0)
    while c.state != "stopped":
        c.step()
    tau = c.tau
    c.step()
    assert c.tau == tau and c.state == "stopped" and 0 < c.stop_duration_s <= bound
    for bad in (-0.1, 1.3, float("nan"), True, "1"):
        with pytest.raises(UsageError, match="override"):
            c.set_override(bad)
    with pytest.raises(UsageError, match="--override"):
        PathClock(plan, DT, lim, override=1.5)
    with pytest.raises(UsageError, match="cycle"):
        PathClock(plan, 0.0, lim)
    tight = tuple(JointLimits(j.name, j.v_max * 0.99, j.a_max, None, j.range, j.unit) for j in lim)
    with pytest.raises(VerificationError, match=r"joint \d \(J\d\) velocity peak"):
        PathClock(plan, DT, tight)
    with pytest.raises(TaskError, match="limits: 2 joints"):
        PathClock(plan, DT, lim[:2])
    done = PathClock(plan, DT, lim, stop_bound=False)
    run_clock(done)
    assert done.state == "done" and done.tau == plan.total_time and not done.hold()
    done.stop()
    assert done.stop_duration_s == 0.0 and done.state == "done"

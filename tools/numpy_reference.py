"""A vectorised NumPy implementation of every benchmark key, on the benchmark's own inputs.

The issues set their speed bars against "a vectorised NumPy implementation on this
machine". This is that implementation, so the ratio can be measured here rather than
quoted from another machine:

    cargo build --release --features std --example bench
    target/release/examples/bench --dump /tmp/bench-dump.json
    python3 tools/numpy_reference.py /tmp/bench-dump.json

It follows MODEL.md with the array layout NumPy is fastest at (float32, the hypotheses as
the contiguous last axis of the planning arrays, preallocated buffers and in-place
ufuncs). It first checks that it computes what the library computed on the same inputs,
for the benchmark's beta and uniform prior and for a second beta with a non-uniform prior
(the dump holds both), then prints
the median milliseconds of each key, measured as `examples/bench.rs` measures (three
warm-up calls, then repeats for at least 0.3 s and at least 5 times). `--json` prints one
JSON object instead of the table; `--check` only checks (CI runs it: a second
implementation of MODEL.md agreeing with the library on the benchmark's inputs).
"""
import json
import math
import sys
import time

import numpy as np

F32 = np.float32
UP, DOWN, LEFT, RIGHT = range(4)


class World:
    """The gridworld of MODEL.md §1: successor table, noise, colours, goal."""

    def __init__(self, spec, colours):
        w, h = spec["width"], spec["height"]
        self.S, self.A, self.T = w * h, 4, spec["horizon"]
        self.goal, self.eps = spec["goal"], spec["eps"]
        self.goal_reward = spec["goal_reward"]
        nxt = np.empty((self.S, 4), dtype=np.intp)
        for s in range(self.S):
            x, y = s % w, s // w
            moves = [(x, y - 1), (x, y + 1), (x - 1, y), (x + 1, y)]
            for a, (nx, ny) in enumerate(moves):
                nxt[s, a] = ny * w + nx if 0 <= nx < w and 0 <= ny < h else s
        nxt[self.goal, :] = self.goal
        self.next = nxt
        # P(s'|s,a) = (1 - 4 eps / 3) [s' = next(s, a)] + eps / 3 * sum_a' [s' = next(s, a')]
        self.c_own = F32(1.0 - 4.0 * self.eps / 3.0)
        self.c_all = F32(self.eps / 3.0)
        self.colours = np.asarray(colours, dtype=np.intp)
        # one-hot of each cell's landing colour; the goal lands nothing (R_goal is separate)
        onehot = np.zeros((self.S, 4), dtype=F32)
        onehot[np.arange(self.S), self.colours] = 1.0
        onehot[self.goal] = 0.0
        self.onehot = onehot

    def landing_rewards(self, thetas):
        """`r(s')` of every cell for every hypothesis, shape (S, N)."""
        r = self.onehot @ thetas.T
        r[self.goal] = self.goal_reward
        return np.ascontiguousarray(r, dtype=F32)


class SoftPlanner:
    """Soft value iteration (MODEL.md §4) for many reward lanes at once.

    Lanes are the last axis: `N` hypotheses, or betas x calibration rewards. Buffers
    are allocated once per lane count; each step is a fixed list of in-place ufuncs, with
    the sums and maxima over the four actions written out (a NumPy reduction over the
    middle axis costs 20 us even for a few lanes).
    """

    def __init__(self, world, lanes):
        self.w = world
        S, A = world.S, world.A
        self.x = np.empty((S, lanes), F32)
        self.q = np.empty((S, A, lanes), F32)
        self.e = np.empty((S, A, lanes), F32)
        self.m = np.empty((S, 1, lanes), F32)
        self.z = np.empty((S, 1, lanes), F32)
        self.u = np.empty((S, lanes), F32)
        self.v = np.empty((S, lanes), F32)

    def _sum4(self, a, out):
        np.add(a[:, 0], a[:, 1], out=out)
        np.add(out, a[:, 2], out=out)
        np.add(out, a[:, 3], out=out)

    def steps(self, rewards, beta):
        """Yield `(t, log_pi_t)` for t = T-1 .. 0, log_pi_t of shape (S, A, lanes).

        `beta` is a scalar or a per-lane array (shape (lanes,)). The yielded array is
        overwritten at the next step.
        """
        w = self.w
        q, e, m, z, u, v = self.q, self.e, self.m[:, 0], self.z[:, 0], self.u, self.v
        beta = np.asarray(beta, F32)
        v.fill(0.0)
        for t in range(w.T - 1, -1, -1):
            np.add(rewards, v, out=self.x)
            np.take(self.x, w.next, axis=0, out=q)  # x[next(s, a)]
            self._sum4(q, u)
            u *= w.c_all
            q *= w.c_own
            q += u[:, None, :]  # Q_t(s, a)
            q[w.goal] = v[w.goal]  # absorbing goal: every action returns with reward 0
            np.maximum(q[:, 0], q[:, 1], out=m)
            np.maximum(m, q[:, 2], out=m)
            np.maximum(m, q[:, 3], out=m)
            q -= self.m
            q *= beta  # beta (Q - max Q)
            np.exp(q, out=e)
            self._sum4(e, z)
            np.log(z, out=z)
            q -= self.z  # log pi_t
            # V_t = max Q + log sum exp(beta (Q - max Q)) / beta
            np.divide(z, beta, out=v)
            v += m
            yield t, q


def log_softmax_rows(x):
    m = x.max(axis=-1, keepdims=True)
    z = x - m
    return z - np.log(np.exp(z).sum(axis=-1, keepdims=True))


def normalise(logw):
    m = logw.max()
    return logw - (m + np.log(np.exp(logw - m).sum()))


class Trajs:
    """Trajectories as NumPy holds them: states (K, T+1), actions (K, T), lengths (K,),
    padded with zeros. Made once from the dump; the timed work starts from these."""

    def __init__(self, trajs, T):
        k = len(trajs)
        self.states = np.zeros((k, T + 1), np.intp)
        self.actions = np.zeros((k, T), np.intp)
        self.lens = np.zeros(k, np.intp)
        for j, tr in enumerate(trajs):
            L = len(tr["actions"])
            self.states[j, : L + 1] = tr["states"]
            self.actions[j, :L] = tr["actions"]
            self.lens[j] = L

    def __getitem__(self, rows):
        out = Trajs([], self.actions.shape[1])
        out.states, out.actions, out.lens = self.states[rows], self.actions[rows], self.lens[rows]
        return out


def prefix_features(world, trajs):
    """Cumulative features after 0..T transitions, shape (K, T+1, 5): colours, goal flag."""
    states, lens = trajs.states, trajs.lens
    k, T = states.shape[0], states.shape[1] - 1
    landed = states[:, 1:]
    active = np.arange(T)[None, :] < lens[:, None]
    step = np.zeros((k, T + 1, 5), F32)
    step[:, 1:, :4] = world.onehot[landed] * active[..., None]
    step[:, 1:, 4] = (landed == world.goal) & active
    return np.cumsum(step, axis=1)


def features(world, trajs):
    """Phi(xi) and k(xi) of whole trajectories, shape (K, 5)."""
    return prefix_features(world, trajs)[np.arange(len(trajs.lens)), trajs.lens]


def returns(world, thetas, feats):
    """r(xi) = theta . Phi + R_goal k for every hypothesis (rows) and trajectory (columns)."""
    return thetas @ feats[..., :4].T + world.goal_reward * feats[..., 4]


# ---------------------------------------------------------------- updates (MODEL.md §5, §6)


def demo_loglik(world, planner, thetas, beta, traj):
    """log P(xi | theta_i, beta) for all hypotheses: one backward pass, read at (t, s_t, a_t)."""
    states, actions, L = traj.states[0], traj.actions[0], traj.lens[0]
    out = np.zeros(len(thetas), F32)
    rewards = world.landing_rewards(thetas)
    for t, logpi in planner.steps(rewards, beta):
        if t < L:
            out += logpi[states[t], actions[t]]
    return out


def demo_update(world, planner, thetas, logw, beta, traj):
    return normalise(logw + demo_loglik(world, planner, thetas, beta, traj))


def comparison_update(world, thetas, logw, beta, pair, preferred_a):
    f = features(world, pair)
    x = beta * returns(world, thetas, (f[0] - f[1]) if preferred_a else (f[1] - f[0]))
    return normalise(logw - np.logaddexp(F32(0.0), -x))


def estop_update(world, thetas, logw, beta, traj, stop):
    pf = prefix_features(world, traj)[0, : traj.lens[0] + 1]  # (L+1, 5)
    lp = log_softmax_rows(beta * returns(world, thetas, pf))
    return normalise(logw + lp[:, stop])


# ---------------------------------------------------------------- beta fitting (MODEL.md §7a)

BETA_MIN, BETA_MAX = 1e-3, 1e3
SCAN = np.linspace(math.log(BETA_MIN), math.log(BETA_MAX), 61)
GOLD = (math.sqrt(5.0) - 1.0) / 2.0
TOL = math.log1p(1e-4)


class DemoObjective:
    """f(beta) of a demonstration calibration set, for a batch of betas in one pass.

    Lanes are (beta, calibration reward) pairs; each demonstration's actions are read
    from its own reward's lanes during the pass.
    """

    def __init__(self, world, cal):
        self.w = world
        rewards = []
        index = []
        for c in cal:
            r = tuple(c["reward"])
            if r not in rewards:
                rewards.append(r)
            index.append(rewards.index(r))
        self.rewards = np.array(rewards, F32)
        self.R = len(rewards)
        demo_reward = np.array(index, np.intp)
        demos = Trajs([c["demo"] for c in cal], world.T)
        # per step t: the (cell * A + action, reward) read from the live demonstrations
        self.reads = []
        for t in range(world.T):
            live = np.nonzero(demos.lens > t)[0]
            sa = demos.states[live, t] * world.A + demos.actions[live, t]
            self.reads.append((sa, demo_reward[live]) if live.size else None)
        self.landing = world.landing_rewards(self.rewards)  # (S, R)
        self.planners = {}

    def __call__(self, log_betas):
        b = len(log_betas)
        lanes = b * self.R
        planner = self.planners.get(lanes)
        if planner is None:
            planner = self.planners[lanes] = SoftPlanner(self.w, lanes)
        beta = np.repeat(np.exp(np.asarray(log_betas)), self.R).astype(F32)
        rewards = np.tile(self.landing, (1, b))  # lane j = beta j // R, reward j % R
        total = np.zeros(b, np.float64)
        for t, logpi in planner.steps(rewards, beta):
            if self.reads[t] is not None:
                sa, r = self.reads[t]
                rows = logpi.reshape(-1, b, self.R)[sa, :, r]  # (live, b)
                total += rows.sum(axis=0, dtype=np.float64)
        return total


class ComparisonObjective:
    """f(beta) of a comparison calibration set: the return differences, once."""

    def __init__(self, world, cal):
        fa = features(world, Trajs([c["a"] for c in cal], world.T))
        fb = features(world, Trajs([c["b"] for c in cal], world.T))
        sign = np.array([1.0 if c["preferred_a"] else -1.0 for c in cal])
        rew = np.array([c["reward"] for c in cal], np.float64)
        d = fa.astype(np.float64) - fb
        self.diff = sign * ((rew * d[:, :4]).sum(axis=1) + world.goal_reward * d[:, 4])

    def __call__(self, log_betas):
        x = np.exp(np.asarray(log_betas))[:, None] * self.diff[None, :]
        return -np.logaddexp(0.0, -x).sum(axis=1)


def golden(lo, hi):
    """Golden-section geometry `(lo, hi, c, d)`, c < d the interior points."""
    return lo, hi, hi - (hi - lo) * GOLD, lo + (hi - lo) * GOLD


def golden_step(g, keep_upper):
    """Shrink towards `[c, hi]` or `[lo, d]`, reusing the kept interior point."""
    lo, hi, c, d = g
    if keep_upper:
        return c, hi, d, c + (hi - c) * GOLD
    return lo, d, d - (d - lo) * GOLD, c


def fit_mle(objective, lookahead):
    """§7a: 61-point scan (one batch), then golden-section search, then the bound rule.

    Golden-section points are evaluated `lookahead` iterations ahead in one batch (every
    point the next iterations might need), which gives the same bracket sequence as one
    evaluation per iteration in fewer, wider passes.
    """
    f_scan = objective(SCAN)
    k = int(len(SCAN) - 1 - np.argmax(f_scan[::-1]))  # ties go to the larger beta
    g = golden(SCAN[max(k - 1, 0)], SCAN[min(k + 1, len(SCAN) - 1)])
    memo = {}

    def need(g, depth, out):
        if depth < 0 or g[1] - g[0] < TOL:
            return
        out.extend(p for p in g[2:] if p not in memo)
        need(golden_step(g, True), depth - 1, out)
        need(golden_step(g, False), depth - 1, out)

    def f(x):
        if x not in memo:
            todo = [x]
            need(g, lookahead, todo)
            todo = list(dict.fromkeys(todo))
            for p, v in zip(todo, objective(np.array(todo))):
                memo[p] = v
        return memo[x]

    while g[1] - g[0] >= TOL:
        g = golden_step(g, f(g[3]) >= f(g[2]))  # ties go to the larger beta
    mid = 0.5 * (g[0] + g[1])
    f_mid = objective(np.array([mid]))[0]
    if f_scan[-1] >= f_mid:
        return BETA_MAX, f_scan[-1], "upper"
    if f_scan[0] >= f_mid:
        return BETA_MIN, f_scan[0], "lower"
    return math.exp(mid), f_mid, None


# ---------------------------------------------------------------- expected information gain (§9)


def eig_comparisons(world, thetas, w, beta, pool, pairs):
    used = np.unique(pairs)
    f = np.zeros((len(pool.lens), 5), F32)
    f[used] = features(world, pool[used])
    x = beta * returns(world, thetas, f[pairs[:, 0]] - f[pairs[:, 1]])  # (N, pairs)
    # H(sigma(x)) = softplus(-x) + (1 - sigma(x)) x, with sigma(x) = exp(-softplus(-x))
    sp = np.logaddexp(F32(0.0), -x)
    pa = np.exp(-sp)
    h_each = w @ (sp + (1.0 - pa) * x)
    m = w @ pa
    h_mix = -(m * np.log(m)) - (1.0 - m) * np.log1p(-m)
    return np.maximum(h_mix - h_each, 0.0)


def eig_estops(world, thetas, w, beta, trajs):
    pf = prefix_features(world, trajs)  # (K, T+1, 5): stop times 0..T
    k, t1 = pf.shape[:2]
    x = beta * returns(world, thetas, pf.reshape(k * t1, 5)).reshape(-1, k, t1)
    short = trajs.lens < t1 - 1
    if short.any():  # stop times beyond a trajectory's length are not outcomes
        x[:, np.arange(t1)[None, :] > trajs.lens[:, None]] = -np.inf
    x -= x.max(axis=-1, keepdims=True)
    p = np.exp(x)
    z = p.sum(axis=-1, keepdims=True)
    p /= z
    x -= np.log(z)  # log P(t)
    with np.errstate(invalid="ignore"):
        px = p * x
    if short.any():
        px[np.isnan(px)] = 0.0  # 0 log 0
    h_each = -np.tensordot(w, px.sum(axis=-1), axes=1)
    mix = np.tensordot(w, p, axes=1)
    h_mix = -(mix * np.log(np.where(mix > 0, mix, 1.0))).sum(axis=-1)
    return np.maximum(h_mix - h_each, 0.0)


class DemoEig:
    """§9 demonstrations: one backward pass for all hypotheses keeping the whole log-policy
    table (T x S*A x N floats, 40 MB here), M samples per start drawn from the posterior and
    the noisy dynamics, each sample's log-likelihood under every hypothesis, and the KL of
    each sample's posterior to the prior."""

    def __init__(self, world, n):
        T, S, A = world.T, world.S, world.A
        self.w = world
        self.planner = SoftPlanner(world, n)
        # one extra all-zero row per step: steps after a sample ended read it
        self.table = np.zeros((T, S * A + 1, n), F32)

    def __call__(self, thetas, logw, beta, starts, m, rng):
        wd = self.w
        T, S, A = wd.T, wd.S, wd.A
        for t, logpi in self.planner.steps(wd.landing_rewards(thetas), beta):
            self.table[t, : S * A] = logpi.reshape(S * A, -1)
        w = np.exp(logw)
        k = len(starts) * m
        hyp = np.minimum(np.searchsorted(np.cumsum(w), rng.random(k) * w.sum()), len(w) - 1)
        s = np.repeat(np.asarray(starts, np.intp), m)
        rows = np.full((T, k), S * A, np.intp)
        for t in range(T):
            live = s != wd.goal
            if not live.any():
                break
            pi = np.exp(self.table[t, s[:, None] * A + np.arange(A), hyp[:, None]])  # (k, A)
            a = np.minimum((pi.cumsum(axis=1) < rng.random(k)[:, None]).sum(axis=1), A - 1)
            # the intended move with 1 - eps, each other move with eps / 3
            slip = rng.random(k) < wd.eps
            moved = np.where(slip, (a + rng.integers(1, A, k)) % A, a)
            rows[t] = np.where(live, s * A + a, S * A)
            s = np.where(live, wd.next[s, moved], s)
        ll = np.zeros((k, len(w)), F32)
        for t in range(T):
            ll += self.table[t, rows[t]]
        lp = logw[None, :] + ll
        lp -= lp.max(axis=1, keepdims=True)
        lp -= np.log(np.exp(lp).sum(axis=1, keepdims=True))  # log p(i | xi_m)
        kl = (np.exp(lp) * (lp - logw[None, :])).sum(axis=1).reshape(len(starts), m)
        kl = np.maximum(kl, 0.0)
        return kl.mean(axis=1), kl.std(axis=1, ddof=1) / math.sqrt(m)


# ---------------------------------------------------------------- timing and checks


def median_ms(f):
    for _ in range(3):
        f()
    times = []
    start = time.perf_counter()
    while len(times) < 5 or (time.perf_counter() - start < 0.3 and len(times) < 10_000):
        t = time.perf_counter()
        f()
        times.append((time.perf_counter() - t) * 1e3)
    times.sort()
    return times[len(times) // 2]


def check(name, ok, detail):
    print(f"check {name:<24} {'ok' if ok else 'FAILED'}  {detail}", file=sys.stderr)
    return ok


def main():
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    if len(args) != 1:
        sys.exit(__doc__)
    d = json.load(open(args[0]))
    world = World(d["world"], d["colours"])
    thetas = np.array(d["thetas"], F32)
    n = len(thetas)
    planner = SoftPlanner(world, n)
    T = world.T
    demo, pair, stop = Trajs([d["demo"]], T), Trajs([d["demo"], d["other"]], T), d["estop_stop"]
    demo_fit, comp_fit = DemoObjective(world, d["demo_cal"]), ComparisonObjective(world, d["comp_cal"])
    pool, pairs = Trajs(d["pool"], T), np.array(d["pairs"], np.intp)
    estop_trajs, m = Trajs(d["estop_trajectories"], T), d["demo_samples"]
    demo_eig = DemoEig(world, n)
    starts = np.arange(world.S)

    ok = True
    for c in d["cases"]:
        beta, logw = F32(c["beta"]), np.array(c["prior_logw"], F32)
        w = np.exp(logw)
        print(f"beta = {c['beta']}, prior entropy {-(w * logw).sum():.3f} nats:", file=sys.stderr)
        got = demo_update(world, planner, thetas, logw, beta, demo)
        diff = np.abs(got - c["demo_update_logw"]).max()
        ok &= check("demo_update", diff < 2e-4, f"max |log w - library| = {diff:.2e}")
        got = comparison_update(world, thetas, logw, beta, pair, True)
        diff = np.abs(got - c["comparison_update_logw"]).max()
        ok &= check("comparison_update", diff < 3e-5, f"max |log w - library| = {diff:.2e}")
        got = estop_update(world, thetas, logw, beta, demo, stop)
        diff = np.abs(got - c["estop_update_logw"]).max()
        ok &= check("estop_update", diff < 3e-5, f"max |log w - library| = {diff:.2e}")
        diff = np.abs(eig_comparisons(world, thetas, w, beta, pool, pairs) - c["eig_comparisons"]).max()
        ok &= check("eig_comparisons", diff < 1e-5, f"max |EIG - library| = {diff:.2e} nats")
        diff = np.abs(eig_estops(world, thetas, w, beta, estop_trajs) - c["eig_estops"]).max()
        ok &= check("eig_estops", diff < 1e-5, f"max |EIG - library| = {diff:.2e} nats")
        # Monte Carlo, two independent estimates: their means over the starts within
        # 4 standard errors, and start by start a mean squared z-score near 1
        eig, se = demo_eig(thetas, logw, beta, starts, m, np.random.default_rng(1))
        lib_eig, lib_se = np.array(c["eig_demos"]), np.array(c["eig_demos_std_error"])
        gap = abs(eig.mean() - lib_eig.mean())
        se_gap = math.sqrt((se**2).sum() + (lib_se**2).sum()) / len(eig)
        z2 = float(np.mean((eig - lib_eig) ** 2 / np.maximum(se**2 + lib_se**2, 1e-8)))
        ok &= check("eig_demos", gap < 4 * se_gap and z2 < 2.5,
                    f"mean EIG {eig.mean():.4f} (library {lib_eig.mean():.4f}), "
                    f"gap {gap / se_gap:.2f} standard errors, mean z^2 per start {z2:.2f}")
    for name, obj in [("fit_demos", demo_fit), ("fit_comparisons", comp_fit)]:
        b, f, bound = fit_mle(obj, 3)
        lib = d[name]
        # f32 rounding moves f by ~1e-7 of itself, which near a flat maximum moves the
        # argmax by ~1e-3: the library's estimate must be a maximum of this f to rounding
        f_lib_beta = obj(np.array([math.log(lib["beta"])]))[0]
        same = (bound == lib["bound"] and abs(b / lib["beta"] - 1.0) < 1e-2
                and max(abs(f - lib["log_likelihood"]), abs(f - f_lib_beta)) < 1e-6 * abs(f))
        ok &= check(name, same, f"beta {b:.5f} (library {lib['beta']:.5f}), "
                    f"f {f:.5f} (library {lib['log_likelihood']:.5f}), bound {bound}")
    if not ok:
        sys.exit("the NumPy reference does not compute what the library computed")
    if "--check" in sys.argv:
        return

    bench = d["cases"][0]
    beta, logw = F32(bench["beta"]), np.array(bench["prior_logw"], F32)
    w = np.exp(logw)
    rng = np.random.default_rng(7)
    results = {
        "demo_update_ms": median_ms(lambda: demo_update(world, planner, thetas, logw, beta, demo)),
        "comparison_update_ms": median_ms(lambda: comparison_update(world, thetas, logw, beta, pair, True)),
        "estop_update_ms": median_ms(lambda: estop_update(world, thetas, logw, beta, demo, stop)),
    }
    for name, obj in [("fit_demos_20_ms", demo_fit), ("fit_comparisons_20_ms", comp_fit)]:
        # the fastest look-ahead depth, so that NumPy is timed at its best
        best = min((median_ms(lambda: fit_mle(obj, depth)), depth) for depth in range(0, 5))
        results[name] = best[0]
        print(f"{name}: fastest golden-section look-ahead {best[1]}", file=sys.stderr)
    results["eig_comparisons_100_ms"] = median_ms(lambda: eig_comparisons(world, thetas, w, beta, pool, pairs))
    results["eig_estops_50_ms"] = median_ms(lambda: eig_estops(world, thetas, w, beta, estop_trajs))
    results["eig_demos_100x8_ms"] = median_ms(lambda: demo_eig(thetas, logw, beta, starts, m, rng))
    if "--json" in sys.argv:
        print(json.dumps({k: round(v, 6) for k, v in results.items()}))
    else:
        print(f"{'operation':<28} {'median ms':>12}")
        for k, v in results.items():
            print(f"{k:<28} {v:>12.4f}")


if __name__ == "__main__":
    main()

"""betafit over ctypes: a thin Python module on the C ABI (include/betafit.h).

No build step beyond cargo: `cargo build --release -p betafit-ffi --lib` makes
target/release/libbetafit_ffi.so, which this module loads (or the path in the
environment variable BETAFIT_LIB). Run as a script, it performs the study of
examples_c/quickstart.c and prints the same lines:

    python3 examples_c/betafit.py [seed]

`python3 examples_c/betafit.py marginal [seed]` runs a short study of the
Marginal class (no calibration, MODEL.md §7c) instead.
"""
import ctypes
import math
import os
import sys
from pathlib import Path as _FsPath

_here = _FsPath(__file__).resolve().parent
_lib_path = os.environ.get("BETAFIT_LIB", str(_here.parent / "target" / "release" / "libbetafit_ffi.so"))
lib = ctypes.CDLL(_lib_path)

MAX_HORIZON = 64
FEEDBACK_DEMONSTRATION, FEEDBACK_COMPARISON, FEEDBACK_ESTOP, FEEDBACK_CHOICE = 0, 1, 2, 3
PREFER_A, PREFER_B = 0, 1
Cell = ctypes.c_uint16  # bf_cell: a cell or start cell, y * width + x
START_RANDOM = 0xFFFF  # BF_START_RANDOM (a bf_cell): a random non-goal start per trajectory
BIAS_NONE, BIAS_EXTREMAL, BIAS_OPTIMISM = 0, 1, 2
# Object sizes in u64 words (BF_*_WORDS in the header).
WORLD_WORDS, LEARNER_WORDS, PERSON_WORDS, MARGINAL_WORDS = 40, 64, 48, 64
BETA_GRID_POINTS = 61


class Reward(ctypes.Structure):
    _fields_ = [("w", ctypes.c_float * 4)]


class Trajectory(ctypes.Structure):
    _fields_ = [
        ("cells", ctypes.POINTER(Cell)),
        ("n_cells", ctypes.c_size_t),
        ("actions", ctypes.POINTER(ctypes.c_uint8)),
        ("n_actions", ctypes.c_size_t),
    ]


class Selection(ctypes.Structure):
    _fields_ = [
        ("kind", ctypes.c_uint32),
        ("index", ctypes.c_uint32),
        ("eig", ctypes.c_float),
        ("best_eig", ctypes.c_float * 4),
    ]


class DemoEig(ctypes.Structure):
    _fields_ = [("eig", ctypes.c_float), ("std_error", ctypes.c_float)]


class Summary(ctypes.Structure):
    _fields_ = [
        ("mean", ctypes.c_float * 4),
        ("map_theta", ctypes.c_float * 4),
        ("entropy", ctypes.c_float),
        ("map_index", ctypes.c_uint32),
    ]


class BetaBayes(ctypes.Structure):
    _fields_ = [(n, ctypes.c_float) for n in ("median", "q05", "q95", "q", "quantile")]


class Regret(ctypes.Structure):
    _fields_ = [(n, ctypes.c_float) for n in ("r_true", "r_hat", "r_rand", "normalised", "reward_mse")]


P = ctypes.c_void_p
_sigs = {
    "bf_status_str": ([ctypes.c_uint32], ctypes.c_char_p),
    "bf_version": ([], ctypes.c_char_p),
    "bf_colours_random": ([ctypes.c_uint64, P, ctypes.c_size_t], ctypes.c_uint32),
    "bf_world_init_paper": ([P, P, ctypes.c_size_t], ctypes.c_uint32),
    "bf_learner_storage_size": ([P, ctypes.c_size_t, ctypes.POINTER(ctypes.c_size_t)], ctypes.c_uint32),
    "bf_learner_init": ([P, P, ctypes.c_size_t, P, ctypes.c_size_t], ctypes.c_uint32),
    "bf_learner_set_beta": ([P, ctypes.c_uint32, ctypes.c_float], ctypes.c_uint32),
    "bf_learner_observe_demonstration": ([P, P], ctypes.c_uint32),
    "bf_learner_observe_comparison": ([P, P, P, ctypes.c_uint32], ctypes.c_uint32),
    "bf_learner_observe_estop": ([P, P, ctypes.c_size_t], ctypes.c_uint32),
    "bf_learner_summary": ([P, ctypes.POINTER(Summary)], ctypes.c_uint32),
    "bf_learner_log_weights": ([P, P, ctypes.c_size_t], ctypes.c_uint32),
    "bf_learner_regret": ([P, Reward, Cell, ctypes.POINTER(Regret)], ctypes.c_uint32),
    "bf_learner_demo_selection_scratch_size": (
        [P, ctypes.c_size_t, ctypes.c_size_t, ctypes.POINTER(ctypes.c_size_t)], ctypes.c_uint32),
    "bf_learner_select_demonstration": (
        [P, P, ctypes.c_size_t, ctypes.c_size_t, ctypes.c_uint64, P, ctypes.c_size_t, P,
         ctypes.c_size_t, P],
        ctypes.c_uint32,
    ),
    "bf_learner_generate_scratch_size": (
        [P, ctypes.c_size_t, ctypes.POINTER(ctypes.c_size_t)], ctypes.c_uint32),
    "bf_learner_generate_trajectories": (
        [P, ctypes.c_float, Cell, ctypes.c_uint64, P, ctypes.c_size_t, P,
         ctypes.c_size_t, P, ctypes.c_size_t, P, ctypes.c_size_t],
        ctypes.c_uint32,
    ),
    "bf_marginal_storage_size": (
        [P, ctypes.c_size_t, ctypes.c_size_t, ctypes.POINTER(ctypes.c_size_t)], ctypes.c_uint32),
    "bf_marginal_init": ([P, P, ctypes.c_size_t, P, ctypes.c_size_t], ctypes.c_uint32),
    "bf_marginal_observe_demonstration": ([P, P], ctypes.c_uint32),
    "bf_marginal_observe_comparison": ([P, P, P, ctypes.c_uint32], ctypes.c_uint32),
    "bf_marginal_observe_estop": ([P, P, ctypes.c_size_t], ctypes.c_uint32),
    "bf_marginal_summary": ([P, ctypes.POINTER(Summary)], ctypes.c_uint32),
    "bf_marginal_log_weights": ([P, P, ctypes.c_size_t], ctypes.c_uint32),
    "bf_marginal_beta": ([P, ctypes.c_uint32, ctypes.c_float, ctypes.POINTER(BetaBayes)], ctypes.c_uint32),
    "bf_marginal_beta_log_probs": ([P, ctypes.c_uint32, P, ctypes.c_size_t], ctypes.c_uint32),
    "bf_marginal_grid_betas": ([P, P, ctypes.c_size_t], ctypes.c_uint32),
    "bf_marginal_reset": ([P], ctypes.c_uint32),
    "bf_person_init": ([P, P, Reward, P, ctypes.c_size_t, ctypes.c_uint64], ctypes.c_uint32),
    "bf_person_set_bias": ([P, ctypes.c_float, ctypes.c_uint32, ctypes.c_float], ctypes.c_uint32),
    "bf_person_scratch_len": ([P, ctypes.POINTER(ctypes.c_size_t)], ctypes.c_uint32),
    "bf_person_demonstrate": (
        [P, Cell, P, ctypes.c_size_t, P, ctypes.c_size_t, P, ctypes.c_size_t,
         ctypes.POINTER(ctypes.c_size_t)],
        ctypes.c_uint32,
    ),
    "bf_person_compare": ([P, P, P, ctypes.POINTER(ctypes.c_uint32)], ctypes.c_uint32),
    "bf_person_estop": ([P, P, ctypes.POINTER(ctypes.c_size_t)], ctypes.c_uint32),
}
for _name, (_args, _res) in _sigs.items():
    _f = getattr(lib, _name)
    _f.argtypes, _f.restype = _args, _res


class BetafitError(Exception):
    """A call returned a status other than BF_STATUS_OK."""

    def __init__(self, status):
        self.status = status
        super().__init__(f"{lib.bf_status_str(status).decode()} (status {status})")


def _check(status):
    if status != 0:
        raise BetafitError(status)


def _ref(x):
    return ctypes.cast(ctypes.byref(x), P)


def _words(n):
    return (ctypes.c_uint64 * n)()


class Path:
    """A trajectory with its own arrays."""

    def __init__(self, cells, actions):
        self.cells = (Cell * len(cells))(*cells)
        self.actions = (ctypes.c_uint8 * max(1, len(actions)))(*actions)
        self.traj = Trajectory(self.cells, len(cells), self.actions, len(actions))

    def __len__(self):
        return self.traj.n_actions


class World:
    """The paper's world (10 x 10, eps 0.1, T 25) with colours from a seed or given."""

    def __init__(self, seed=None, colours=None):
        if colours is None:
            buf = (ctypes.c_uint8 * 100)()
            _check(lib.bf_colours_random(seed, buf, 100))
        else:
            buf = (ctypes.c_uint8 * len(colours))(*colours)
        self.obj = _words(WORLD_WORDS)
        _check(lib.bf_world_init_paper(self.obj, buf, len(buf)))
        self.cells = 100
        self.horizon = 25


class Learner:
    """A learner over n super-Fibonacci hypotheses; owns its storage buffer."""

    def __init__(self, world, n):
        need = ctypes.c_size_t()
        _check(lib.bf_learner_storage_size(world.obj, n, ctypes.byref(need)))
        self.storage = _words((need.value + 7) // 8)
        self.obj = _words(LEARNER_WORDS)  # never copied: ctypes arrays stay in place
        self.n = n
        self.horizon = world.horizon
        _check(lib.bf_learner_init(self.obj, world.obj, n, self.storage, ctypes.sizeof(self.storage)))

    def set_beta(self, feedback, beta):
        _check(lib.bf_learner_set_beta(self.obj, feedback, beta))

    def observe_demonstration(self, path):
        _check(lib.bf_learner_observe_demonstration(self.obj, _ref(path.traj)))

    def observe_comparison(self, a, b, preferred):
        _check(lib.bf_learner_observe_comparison(self.obj, _ref(a.traj), _ref(b.traj), preferred))

    def observe_estop(self, path, stop):
        _check(lib.bf_learner_observe_estop(self.obj, _ref(path.traj), stop))

    def summary(self):
        s = Summary()
        _check(lib.bf_learner_summary(self.obj, ctypes.byref(s)))
        return s

    def log_weights(self):
        out = (ctypes.c_float * self.n)()
        _check(lib.bf_learner_log_weights(self.obj, out, self.n))
        return list(out)

    def select_demonstration(self, starts, samples=8, seed=0):
        """The start whose demonstration has the largest estimated EIG:
        (index into starts, its EIG, [(eig, std_error) per start])."""
        need = ctypes.c_size_t()
        _check(lib.bf_learner_demo_selection_scratch_size(self.obj, len(starts), samples,
                                                          ctypes.byref(need)))
        scratch = _words((need.value + 7) // 8)
        cells = (Cell * len(starts))(*starts)
        eigs = (DemoEig * len(starts))()
        sel = Selection()
        _check(lib.bf_learner_select_demonstration(self.obj, cells, len(starts), samples, seed,
                                                   scratch, need.value, eigs, len(starts),
                                                   ctypes.byref(sel)))
        return sel.index, sel.eig, [(e.eig, e.std_error) for e in eigs]

    def generate(self, k, beta_gen, start=None, seed=0):
        """k candidate Paths sampled from the posterior's soft policies."""
        need = ctypes.c_size_t()
        _check(lib.bf_learner_generate_scratch_size(self.obj, k, ctypes.byref(need)))
        scratch = _words((need.value + 7) // 8)
        t = self.horizon
        cells = (Cell * (k * (t + 1)))()
        actions = (ctypes.c_uint8 * (k * t))()
        lens = (ctypes.c_size_t * k)()
        s = START_RANDOM if start is None else start
        _check(lib.bf_learner_generate_trajectories(self.obj, beta_gen, s, seed, scratch,
                                                    need.value, cells, len(cells), actions,
                                                    len(actions), lens, k))
        return [Path(list(cells[j * (t + 1): j * (t + 1) + n + 1]),
                     list(actions[j * t: j * t + n])) for j, n in enumerate(lens)]

    def regret(self, theta_star, start=0):
        r = Regret()
        _check(lib.bf_learner_regret(self.obj, Reward((ctypes.c_float * 4)(*theta_star)), start, ctypes.byref(r)))
        return r


class Marginal:
    """Reward learning without calibration (MODEL.md §7c): n super-Fibonacci
    hypotheses, each feedback type's beta marginalised over the default
    61-point grid; owns its storage buffer."""

    def __init__(self, world, n):
        need = ctypes.c_size_t()
        _check(lib.bf_marginal_storage_size(world.obj, n, BETA_GRID_POINTS, ctypes.byref(need)))
        self.storage = _words((need.value + 7) // 8)
        self.obj = _words(MARGINAL_WORDS)  # never copied: ctypes arrays stay in place
        self.n = n
        _check(lib.bf_marginal_init(self.obj, world.obj, n, self.storage, ctypes.sizeof(self.storage)))

    def observe_demonstration(self, path):
        _check(lib.bf_marginal_observe_demonstration(self.obj, _ref(path.traj)))

    def observe_comparison(self, a, b, preferred):
        _check(lib.bf_marginal_observe_comparison(self.obj, _ref(a.traj), _ref(b.traj), preferred))

    def observe_estop(self, path, stop):
        _check(lib.bf_marginal_observe_estop(self.obj, _ref(path.traj), stop))

    def summary(self):
        s = Summary()
        _check(lib.bf_marginal_summary(self.obj, ctypes.byref(s)))
        return s

    def log_weights(self):
        out = (ctypes.c_float * self.n)()
        _check(lib.bf_marginal_log_weights(self.obj, out, self.n))
        return list(out)

    def beta(self, feedback, q=0.5):
        """Median, 5 % / 95 % and the q quantile of one type's beta marginal."""
        out = BetaBayes()
        _check(lib.bf_marginal_beta(self.obj, feedback, q, ctypes.byref(out)))
        return out

    def beta_log_probs(self, feedback):
        """(grid betas, log-probabilities) of one type's beta marginal."""
        betas = (ctypes.c_float * BETA_GRID_POINTS)()
        logp = (ctypes.c_float * BETA_GRID_POINTS)()
        _check(lib.bf_marginal_grid_betas(self.obj, betas, BETA_GRID_POINTS))
        _check(lib.bf_marginal_beta_log_probs(self.obj, feedback, logp, BETA_GRID_POINTS))
        return list(betas), list(logp)

    def reset(self):
        _check(lib.bf_marginal_reset(self.obj))


class Person:
    """A simulated person (true reward, beta per type, seed; unbiased until set_bias)."""

    def __init__(self, world, theta, betas, seed):
        self.obj = _words(PERSON_WORDS)
        b = (ctypes.c_float * 4)(*betas)
        _check(lib.bf_person_init(self.obj, world.obj, Reward((ctypes.c_float * 4)(*theta)), b, 4, seed))
        n = ctypes.c_size_t()
        _check(lib.bf_person_scratch_len(world.obj, ctypes.byref(n)))
        self.scratch = (ctypes.c_float * n.value)()

    def set_bias(self, gamma_h=1.0, kind=BIAS_NONE, param=0.0):
        """Myopia gamma_h and a BIAS_* with its alpha or tau (MODEL.md section 8)."""
        _check(lib.bf_person_set_bias(self.obj, gamma_h, kind, param))

    def demonstrate(self, start=0):
        cells = (Cell * (MAX_HORIZON + 1))()
        actions = (ctypes.c_uint8 * MAX_HORIZON)()
        n = ctypes.c_size_t()
        _check(lib.bf_person_demonstrate(self.obj, start, self.scratch, len(self.scratch), cells,
                                         len(cells), actions, len(actions), ctypes.byref(n)))
        return Path(list(cells[: n.value + 1]), list(actions[: n.value]))

    def compare(self, a, b):
        out = ctypes.c_uint32()
        _check(lib.bf_person_compare(self.obj, _ref(a.traj), _ref(b.traj), ctypes.byref(out)))
        return out.value

    def estop(self, path):
        out = ctypes.c_size_t()
        _check(lib.bf_person_estop(self.obj, _ref(path.traj), ctypes.byref(out)))
        return out.value


def quickstart(seed=7):
    """The study of examples_c/quickstart.c, printing the same lines."""
    world = World(seed=seed)
    learner = Learner(world, 1000)
    truth = (0.5, -0.5, 0.5, -0.5)
    person = Person(world, truth, (0.1, 10.0, 1.0, 1.0), seed)
    candidates = []
    for r in range(4):
        w = [0.0] * 4
        w[r] = 1.0
        robot = Person(world, w, (1.0, 1.0, 1.0, 1.0), seed + 1 + r)
        candidates += [robot.demonstrate(0), robot.demonstrate(0)]

    def report(step, what):
        s = learner.summary()
        print(f"obs {step} {what} entropy {s.entropy:.6f} map {s.map_index}")

    demo = person.demonstrate(0)
    learner.observe_demonstration(demo)
    print(f"demonstration length {len(demo)}")
    report(0, "demonstration")
    step = 1
    for k in range(4):
        a, b = candidates[2 * k], candidates[2 * k + 1]
        preferred = person.compare(a, b)
        learner.observe_comparison(a, b, preferred)
        print(f"comparison {k} preferred {'A' if preferred == PREFER_A else 'B'}")
        report(step, "comparison")
        step += 1
    for k in range(4):
        stop = person.estop(candidates[k])
        learner.observe_estop(candidates[k], stop)
        print(f"estop {k} stop {stop} of {len(candidates[k])}")
        report(step, "estop")
        step += 1
    s = learner.summary()
    r = learner.regret(truth, 0)
    print("mean " + " ".join(f"{x:.6f}" for x in s.mean))
    print(f"map {s.map_index} theta " + " ".join(f"{x:.6f}" for x in s.map_theta))
    print(f"entropy {s.entropy:.6f}")
    print(f"regret {r.normalised:.6f} mse {r.reward_mse:.6f}")
    assert not any(math.isnan(w) for w in learner.log_weights())


def marginal_study(seed=7, n=64):
    """Reward learning without calibration on the paper world: a person's two
    demonstrations and three comparisons into a Marginal, printing each
    observation, the log-weights and each observed type's beta marginal (as
    float bits, so that tests/c_programs.rs can replay them through Rust)."""
    import struct

    def bits(x):
        return struct.unpack("<I", struct.pack("<f", x))[0]

    def path_str(p):
        cells = ",".join(str(c) for c in p.cells[: p.traj.n_cells])
        actions = ",".join(str(a) for a in p.actions[: p.traj.n_actions]) or "-"
        return f"{cells} {actions}"

    world = World(seed=seed)
    marginal = Marginal(world, n)
    person = Person(world, (0.5, -0.5, 0.5, -0.5), (2.0, 5.0, 1.0, 1.0), seed)
    for start in (0, 11):
        demo = person.demonstrate(start)
        marginal.observe_demonstration(demo)
        print(f"demonstration {path_str(demo)}")
    for k in range(3):
        a, b = person.demonstrate(22 + k), person.demonstrate(22 + k)
        preferred = person.compare(a, b)
        marginal.observe_comparison(a, b, preferred)
        print(f"comparison {path_str(a)} {path_str(b)} {preferred}")
    print("logw " + " ".join(f"{bits(w):08x}" for w in marginal.log_weights()))
    for k in (FEEDBACK_DEMONSTRATION, FEEDBACK_COMPARISON):
        e = marginal.beta(k)
        print(f"beta {k} " + " ".join(f"{bits(x):08x}" for x in (e.median, e.q05, e.q95)))


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "marginal":
        marginal_study(int(sys.argv[2]) if len(sys.argv) > 2 else 7)
    else:
        quickstart(int(sys.argv[1]) if len(sys.argv) > 1 else 7)

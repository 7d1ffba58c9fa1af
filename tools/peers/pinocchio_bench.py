#!/usr/bin/env python3
"""Time Pinocchio on the reference excavator, with the Python call overhead
accounted for explicitly.

    .venv/bin/python tools/peers/pinocchio_bench.py --machine config/machine.toml \
        [--n 20000] [--rounds 5] [--seed 1] [--json out/pinocchio_bench.json]

Timed operations (the model of pinocchio_model.build(), random states drawn
as in pinocchio_ref.py: q in the joint range, qd in +-velocity_max, qdd in
+-2 rad/s^2, tip wrench +-1e5 N / +-2e4 N m):
    rnea          pin.rnea(model, data, q, v, a)
    rnea_fext     pin.rnea(model, data, q, v, a, fext)       (tip wrench)
    rnea_derivs   pin.computeRNEADerivatives(model, data, q, v, a)
    rnea_derivs_fext  the same with fext
    crba          pin.crba(model, data, q)
    fk_frames     pin.forwardKinematics(model, data, q); pin.updateFramePlacements(model, data)

Method
------
All inputs are prepared before timing: one contiguous float64 numpy array per
state and argument, and one pin.StdVec_Force per state for fext (so no list ->
std::vector conversion happens inside the timed call). The garbage collector
is disabled while timing.

Each call is timed on its own: t0 = perf_counter_ns(); call; t1 =
perf_counter_ns(); the sample is t1 - t0. The figure reported for an
operation is the MEDIAN over n calls x rounds (each round walks through the
n states once; the operations are interleaved round by round so that load
from other processes on the shared cores hits all of them alike). The median
discards preemptions and interrupts.

A raw sample contains (i) the timer pair and the Python loop step, (ii) the
Boost.Python/eigenpy binding overhead: argument conversion of Model, Data,
the numpy arrays (and the fext vector), dispatch among overloads, and the
conversion of the return value to a new numpy array (or a tuple of three for
the derivatives), and (iii) the C++ work. To remove (i) and (ii) the SAME
function is timed in the same way on a zero-DOF model (pin.Model() with only
the universe joint) with zero-length arrays and a one-element fext: that call
goes through the identical binding path and overload resolution and returns
the same kinds of objects, but its C++ body loops over no joints. Its median
is the overhead of that operation, and

    net = median(raw) - median(same call on the zero-DOF model).

For fk_frames both calls of the pair are done on the zero-DOF model.
Two other figures are printed as a sanity check of the overhead estimate:
the empty timed loop (timer pair + loop step only) and pin.difference(model,
q1, q2) on the real model (two 4-vector conversions and a 4-vector result,
~4 flops of work): if marshalling 4-vectors instead of 0-vectors cost
noticeably more, difference would sit well above the zero-DOF rnea overhead.
The net figure is an estimate of the C++ time of one call in a warm loop; it
still contains Pinocchio's own per-call fixed cost (e.g. the universe's
initialisation), which is part of what a C++ caller pays too.
A batch figure is also printed: the time of a loop of 200 calls without
per-call timers, divided by 200 (median over all such chunks of all rounds),
minus the same for the zero-DOF model; it should agree with the per-call net
figure to within about 15 %.

--cpp also builds and runs pinocchio_bench.cpp: the same algorithms on the
same model (written out from the Python model, no machine data in the C++) and
the same states, called from C++ with no binding at all (header-only Pinocchio
from the wheel's cmeel prefix, Eigen 3 headers from the system, g++ -O3
-DNDEBUG; timed in chunks of 200 calls, median). It is a direct check of the
overhead subtraction. The first build takes minutes (Pinocchio's templates);
the binary is cached in the temporary directory, keyed by a hash of the source,
the flags and the Pinocchio version. Without g++ or the Eigen headers
(apt-get install libeigen3-dev) the C++ column is reported as skipped.

--json OUT writes one JSON line with all figures (ns), for the Rust-side
bench script to print ratios; "-" writes it to stdout.
"""

from __future__ import annotations

import argparse
import gc
import hashlib
import shutil
import subprocess
import tempfile
import json
import os
import platform
import statistics
import sys
import time

import numpy as np
import pinocchio as pin

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import pinocchio_model as pm  # noqa: E402
from pinocchio_ref import Peer  # noqa: E402


def _timed_calls(fn, argsets, out):
    """Per-call samples of fn(*args) for args in argsets, appended to out."""
    clock = time.perf_counter_ns
    append = out.append
    for args in argsets:
        t0 = clock()
        fn(*args)
        t1 = clock()
        append(t1 - t0)


def _timed_pair(fn1, fn2, argsets1, argsets2, out):
    clock = time.perf_counter_ns
    append = out.append
    for a1, a2 in zip(argsets1, argsets2):
        t0 = clock()
        fn1(*a1)
        fn2(*a2)
        t1 = clock()
        append(t1 - t0)


def _timed_empty(argsets, out):
    clock = time.perf_counter_ns
    append = out.append
    for args in argsets:
        t0 = clock()
        t1 = clock()
        append(t1 - t0)


CHUNK = 200  # calls per batch sample


def _batch(fn, argsets, out):
    """Mean time per call over chunks of CHUNK calls without per-call timers."""
    clock = time.perf_counter_ns
    for s in range(0, len(argsets) - CHUNK + 1, CHUNK):
        chunk = argsets[s:s + CHUNK]
        t0 = clock()
        for args in chunk:
            fn(*args)
        out.append((clock() - t0) / CHUNK)


def _batch_pair(fn1, fn2, argsets1, argsets2, out):
    clock = time.perf_counter_ns
    for s in range(0, len(argsets1) - CHUNK + 1, CHUNK):
        chunk = list(zip(argsets1[s:s + CHUNK], argsets2[s:s + CHUNK]))
        t0 = clock()
        for a1, a2 in chunk:
            fn1(*a1)
            fn2(*a2)
        out.append((clock() - t0) / CHUNK)


CPP_SOURCE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "pinocchio_bench.cpp")
CPP_DEFINES = [
    # What the pinocchio CMake target adds for its boost::variant of > 20 joint types.
    "-DBOOST_MPL_LIMIT_LIST_SIZE=30", "-DBOOST_MPL_LIMIT_VECTOR_SIZE=30",
    "-DBOOST_MPL_CFG_NO_PREPROCESSED_HEADERS", "-DBOOST_FUSION_INVOKE_MAX_ARITY=12",
]
CPP_FLAGS = ["-std=c++17", "-O3", "-DNDEBUG"]


def write_cpp_input(path, model, tip, Q, V, A, fexts):
    """Model (from the built pin.Model, not from the TOML) and states as text."""
    bj = model.frames[tip].parentJoint

    def nums(a):
        return " ".join(repr(float(x)) for x in np.asarray(a).ravel())

    with open(path, "w") as fh:
        fh.write(f"gravity {nums(model.gravity.linear)} {nums(model.gravity.angular)}\n")
        fh.write(f"joints {model.njoints - 1}\n")
        for i in range(1, model.njoints):
            jm = model.joints[i]
            concrete = jm.extract()
            axis = getattr(concrete, "axis", np.zeros(3))
            pl = model.jointPlacements[i]
            inert = model.inertias[i]
            fh.write(f"joint {model.names[i]} {jm.shortname()} {model.parents[i]} "
                     f"{nums(pl.rotation)} {nums(pl.translation)} {nums(axis)} "
                     f"{inert.mass!r} {nums(inert.lever)} {nums(inert.inertia)}\n")
        fp = model.frames[tip].placement
        fh.write(f"tip {bj} {nums(fp.rotation)} {nums(fp.translation)}\n")
        fh.write(f"states {len(Q)}\n")
        for k in range(len(Q)):
            f = fexts[k][bj]
            fh.write(f"{nums(Q[k])} {nums(V[k])} {nums(A[k])} {nums(f.linear)} {nums(f.angular)}\n")


def run_cpp(model, tip, Q, V, A, fexts, rounds):
    """Build (cached) and run pinocchio_bench.cpp; return (figures dict, None) or (None, reason)."""
    cxx = shutil.which("g++") or shutil.which("c++")
    if not cxx:
        return None, "no C++ compiler (g++)"
    eigen = next((d for d in ("/usr/include/eigen3", "/usr/local/include/eigen3")
                  if os.path.isfile(os.path.join(d, "Eigen", "Core"))), None)
    if not eigen:
        return None, "no Eigen 3 headers (apt-get install libeigen3-dev)"
    candidates = [os.path.join(sys.prefix, "lib", f"python{sys.version_info[0]}.{sys.version_info[1]}",
                               "site-packages", "cmeel.prefix", "include")]
    d = os.path.dirname(os.path.abspath(pin.__file__))
    while d != os.path.dirname(d):
        candidates.append(os.path.join(d, "include"))
        d = os.path.dirname(d)
    pin_inc = next((c for c in candidates
                    if os.path.isfile(os.path.join(c, "pinocchio", "algorithm", "rnea.hpp"))), None)
    if not pin_inc:
        return None, "pinocchio C++ headers not found in the pin wheel's cmeel prefix"
    cmd_tail = CPP_FLAGS + CPP_DEFINES + ["-I" + pin_inc, "-I" + eigen]
    with open(CPP_SOURCE, "rb") as fh:
        key = hashlib.sha256(fh.read() + " ".join([cxx] + cmd_tail + [pin.__version__]).encode()).hexdigest()[:16]
    build_dir = os.path.join(tempfile.gettempdir(), "pinocchio_bench_cpp")
    os.makedirs(build_dir, exist_ok=True)
    exe = os.path.join(build_dir, f"bench-{key}")
    if not os.path.isfile(exe):
        print(f"building {os.path.basename(CPP_SOURCE)} (takes minutes the first time) ...", flush=True)
        tmp = exe + f".tmp{os.getpid()}"
        proc = subprocess.run([cxx, *cmd_tail, CPP_SOURCE, "-o", tmp], capture_output=True, text=True)
        if proc.returncode != 0:
            return None, "C++ build failed: " + (proc.stderr.strip().splitlines() or ["?"])[0][:300]
        os.replace(tmp, exe)
    inp = os.path.join(build_dir, f"input-{os.getpid()}.txt")
    write_cpp_input(inp, model, tip, Q, V, A, fexts)
    try:
        proc = subprocess.run([exe, inp, str(rounds)], capture_output=True, text=True)
    finally:
        os.unlink(inp)
    if proc.returncode != 0:
        return None, "C++ bench failed: " + proc.stderr.strip()[:300]
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    res["compiler"] = os.path.basename(cxx)
    res["flags"] = " ".join(CPP_FLAGS)
    return res, None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--machine", default="config/machine.toml")
    ap.add_argument("--n", type=int, default=20000, help="states (calls per round)")
    ap.add_argument("--rounds", type=int, default=5, help="passes over the states")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--cpp", action="store_true", help="also build and run the C++ cross-check")
    ap.add_argument("--json", metavar="OUT", help="write the figures as one JSON line ('-' = stdout)")
    args = ap.parse_args(argv)
    if args.n < CHUNK or args.rounds < 1:
        ap.error(f"--n must be >= {CHUNK} and --rounds >= 1")

    peer = Peer(args.machine)
    model, data, tip = peer.model, peer.data, peer.tip
    Q, V, A, F, Mo = peer.draw(args.n, args.seed)
    Q, V, A = ([np.ascontiguousarray(r) for r in X] for X in (Q, V, A))
    fexts = [pm.external_forces(model, tip, F[k], Mo[k]) for k in range(args.n)]

    empty = pin.Model()
    edata = empty.createData()
    z = np.zeros(0)
    efext = pin.StdVec_Force()
    efext.append(pin.Force.Zero())

    n = args.n
    qva = [(model, data, Q[k], V[k], A[k]) for k in range(n)]
    qvaf = [(model, data, Q[k], V[k], A[k], fexts[k]) for k in range(n)]
    qo = [(model, data, Q[k]) for k in range(n)]
    md = [(model, data)] * n
    e_qva = [(empty, edata, z, z, z)] * n
    e_qvaf = [(empty, edata, z, z, z, efext)] * n
    e_q = [(empty, edata, z)] * n
    e_md = [(empty, edata)] * n
    diff = [(model, Q[k], Q[(k + 1) % n]) for k in range(n)]

    # name: (callable or pair, real argsets, zero-DOF argsets)
    ops = {
        "rnea": (pin.rnea, qva, e_qva),
        "rnea_fext": (pin.rnea, qvaf, e_qvaf),
        "rnea_derivs": (pin.computeRNEADerivatives, qva, e_qva),
        "rnea_derivs_fext": (pin.computeRNEADerivatives, qvaf, e_qvaf),
        "crba": (pin.crba, qo, e_q),
        "fk_frames": ((pin.forwardKinematics, pin.updateFramePlacements), (qo, md), (e_q, e_md)),
    }
    raw = {k: [] for k in ops}
    ovh = {k: [] for k in ops}
    batch_raw = {k: [] for k in ops}
    batch_ovh = {k: [] for k in ops}
    empty_loop, difference = [], []

    # Warm-up (page in code, fill caches).
    for name, (fn, real, zero) in ops.items():
        if isinstance(fn, tuple):
            _timed_pair(*fn, *real, [])
            _timed_pair(*fn, *zero, [])
        else:
            _timed_calls(fn, real[: min(n, 2000)], [])
            _timed_calls(fn, zero[: min(n, 2000)], [])

    gc.disable()
    try:
        for _ in range(args.rounds):
            _timed_empty(qva, empty_loop)
            _timed_calls(pin.difference, diff, difference)
            for name, (fn, real, zero) in ops.items():
                if isinstance(fn, tuple):
                    _timed_pair(*fn, *real, raw[name])
                    _timed_pair(*fn, *zero, ovh[name])
                    _batch_pair(*fn, *real, batch_raw[name])
                    _batch_pair(*fn, *zero, batch_ovh[name])
                else:
                    _timed_calls(fn, real, raw[name])
                    _timed_calls(fn, zero, ovh[name])
                    _batch(fn, real, batch_raw[name])
                    _batch(fn, zero, batch_ovh[name])
    finally:
        gc.enable()

    cpp, cpp_skip = (None, "not requested (--cpp)")
    if args.cpp:
        cpp, cpp_skip = run_cpp(model, tip, Q, V, A, fexts, args.rounds)
        if cpp is not None:
            # The C++ program rebuilt the model from the text dump: check it agrees.
            tau0 = pin.rnea(model, data, Q[0], V[0], A[0], fexts[0])
            dev = float(np.max(np.abs(np.array(cpp["tau_wrench_state0"]) - tau0)) / float(np.max(np.abs(tau0))))
            if dev > 1e-12:
                cpp, cpp_skip = None, f"C++ model disagrees with the Python model (rel {dev:.1e})"

    med = statistics.median
    figures = {}
    for name in ops:
        r, o = med(raw[name]), med(ovh[name])
        br, bo = med(batch_raw[name]), med(batch_ovh[name])
        figures[name] = {
            "raw_median_ns": r,
            "overhead_median_ns": o,
            "net_median_ns": r - o,
            "batch_raw_ns": round(br, 1),
            "batch_overhead_ns": round(bo, 1),
            "batch_net_ns": round(br - bo, 1),
            "cpp_ns": cpp["ops"][name] if cpp else None,
        }
    result = {
        "tool": "pinocchio_bench",
        "pinocchio_version": pin.__version__,
        "numpy_version": np.__version__,
        "python": platform.python_version(),
        "machine": args.machine,
        "cpu": platform.processor() or platform.machine(),
        "n": n,
        "rounds": args.rounds,
        "samples_per_op": n * args.rounds,
        "overhead_method": "median of the same pinocchio call on a zero-DOF model "
                           "(universe only, zero-length arrays, same binding path)",
        "empty_timed_loop_median_ns": med(empty_loop),
        "difference_call_median_ns": med(difference),
        "cpp": ({k: cpp[k] for k in ("compiler", "flags", "chunk", "rounds")} if cpp else None),
        "cpp_skipped": None if cpp else cpp_skip,
        "ops": figures,
    }

    print(f"pinocchio {pin.__version__} (python {platform.python_version()}, numpy {np.__version__}); "
          f"{n} states x {args.rounds} rounds = {n * args.rounds} calls per operation")
    print(f"empty timed loop (timer pair + loop step): {med(empty_loop):.0f} ns; "
          f"pin.difference on 4-vectors: {med(difference):.0f} ns")
    print(f"{'operation':<18}{'raw':>8}{'overhead':>10}{'net':>8}   {'batch raw':>9}{'batch ovh':>10}"
          f"{'batch net':>10}{'C++':>8}   (ns per call, medians)")
    for name, f in figures.items():
        c = f"{f['cpp_ns']:>8.0f}" if f["cpp_ns"] is not None else f"{'-':>8}"
        print(f"{name:<18}{f['raw_median_ns']:>8.0f}{f['overhead_median_ns']:>10.0f}{f['net_median_ns']:>8.0f}   "
              f"{f['batch_raw_ns']:>9.0f}{f['batch_overhead_ns']:>10.0f}{f['batch_net_ns']:>10.0f}{c}")
    print("net = raw - overhead, overhead = same call on a zero-DOF model (see the docstring)")
    print("C++: " + (f"same calls without Python ({cpp['compiler']} {cpp['flags']}, chunks of {cpp['chunk']})"
                     if cpp else f"skipped: {cpp_skip}"))

    if args.json:
        line = json.dumps(result, separators=(",", ":"))
        if args.json == "-":
            print(line)
        else:
            out_dir = os.path.dirname(os.path.abspath(args.json))
            os.makedirs(out_dir, exist_ok=True)
            with open(args.json, "w") as fh:
                fh.write(line + "\n")
            print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

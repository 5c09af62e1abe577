"""Step time of the exported C MPC against DAQP's C on the same box QP, in one C program.

Issue 27 item 5 (the C half). The MPC is ``mm.configs.resolve("MPC", Hp=H,
solver="active-set")`` (thesis G3 from the catalogue, Q 1, R 0.1, |u| <= 10 V, Hp = Hu = H,
Ts 0.1 s). A ``--steps`` closed loop of the Python MPC on ``mm.VirtualRig`` (3.5 kg, seed 0)
tracking each reference of ``--references`` (``saturated``: the sine 95 +/- 25 mm at 0.2 Hz of
``bench_mpc_external``, saturated most of the time; ``thesis``: the piecewise levels and
thesis sine of the codegen tests) records the measurements, the previews and the parameter
vectors ``p`` (``MPC.last_parameters``, public).

The MPC is exported with ``mm.codegen.export``; DAQP's C sources are those of the installed
daqp version (``pip download daqp==VER --no-binary :all:``, or ``--daqp-src DIR``; neither:
SKIP). One C program links the export (compiled with the export's own flags,
``mm.codegen.export.CFLAGS`` plus ``-fPIC``, i.e. ``-O2 -ffp-contract=off``) and DAQP's
``csrc`` (``-O2 -ffp-contract=off -fPIC``: the same optimisation; DAQP's Python wheel uses
``-O3 -fassociative-math``, ``--daqp-own-flags`` builds it so). For each recorded step k it
times with ``clock_gettime`` (per call):

* ``NAME_step(s, y_k, preview_k)``: the whole exported step (history, unconstrained law, the
  box QP when a bound is active);
* DAQP on the same box QP (the law's public ``P_v``, ``F_v`` of
  ``qp.box_warm.input_space_qp(law.qp.P, law.qp.Fq, law.layout.iu)``, ``lo <= v <= hi``):
  ``f = F_v p_k`` in C, ``daqp_update_ldp(DAQP_UPDATE_v)`` (only the linear term changes, as
  daqp's ``Model.update(f=...)`` does) and ``daqp_solve`` on a workspace set up once (it keeps
  its working set: warm start); tolerances 1e-12.

The two alternate which goes first, step by step. Every step's u(0) of both is compared (the
largest |u_C - u_DAQP| proves they solve the same QP). A second build of the program, with a
copy of the export instrumented (this harness only, the shipped C untouched), counts per step
the box QP's iterations, Cholesky factorisations, the size of the free block and whether the
Goldfarb-Idnani fallback ran; time is related to them by the timed run's samples.

Results as JSON (``--json PATH``, default ``benchmarks/results/bench_c_daqp.json``; ratios
C / DAQP). ``--quick``: 300 steps, H = 5 and 20, the first reference.

The export takes Hu <= 24 (``emitters.mpc.MAX_HU``), so H = 40 is not a case.

Run: ``python benchmarks/bench_c_daqp.py [--steps 10000] [--horizons 5 10 20 24]``.
"""

from __future__ import annotations

import argparse
import importlib.metadata as metadata
import re
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

import numpy as np
from _results import Results, add_arguments

import mpc_muscle as mm
from mpc_muscle.codegen.export import CFLAGS, find_compiler
from mpc_muscle.qp.box_warm import input_space_qp

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from codegen_support import reference_signal

DAQP_FLAGS = ("-O2", "-ffp-contract=off", "-fPIC")
DAQP_OWN_FLAGS = ("-O3", "-fassociative-math", "-fno-signed-zeros", "-fno-trapping-math",
                  "-fPIC")
#: columns of the program's output, one row per timed step
COLS = ("t_c", "t_d", "t_d_solve", "u_c", "u_d", "status", "d_iter", "d_flag",
        "qp_it", "fallback", "dual_it", "n_chol", "nf_sum", "nf_cube")

HARNESS = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include "@P@.h"
#include "api.h"
#include "utils.h"

#ifdef INSTR
extern int bench_qp_it, bench_fallback, bench_dual_it, bench_nchol;
extern long bench_nf_sum, bench_nf_cube;
#endif

static double now_ns(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec * 1e9 + (double)t.tv_nsec;
}

static double *load(const char *dir, const char *name, size_t count)
{
    char path[4096];
    FILE *f;
    double *buf = malloc(count * sizeof(double) + 8);
    snprintf(path, sizeof path, "%s/%s", dir, name);
    f = fopen(path, "rb");
    if (!f || !buf || fread(buf, sizeof(double), count, f) != count) {
        fprintf(stderr, "cannot read %s\n", path);
        exit(2);
    }
    fclose(f);
    return buf;
}

int main(int argc, char **argv)
{
    const char *dir;
    int n, H, NP, passes, warm, k, i, j, pass, row = 0;
    double u_op, u_min, u_max, lo_v, hi_v;
    double *PV, *FV, *ys, *rs, *ps, *out, *f, *x, *lam, *lo, *hi;
    int *sense;
    DAQPProblem qp;
    DAQPSettings st;
    DAQPWorkspace work;
    DAQPResult res;
    @P@_state s;
    FILE *fo;
    char path[4096];
    if (argc != 11) {
        fprintf(stderr, "usage: dir n H NP passes warm u_op u_min u_max out\n");
        return 2;
    }
    dir = argv[1];
    n = atoi(argv[2]); H = atoi(argv[3]); NP = atoi(argv[4]);
    passes = atoi(argv[5]); warm = atoi(argv[6]);
    u_op = atof(argv[7]); u_min = atof(argv[8]); u_max = atof(argv[9]);
    lo_v = u_min - u_op; hi_v = u_max - u_op;
    PV = load(dir, "PV.bin", (size_t)H * H);
    FV = load(dir, "FV.bin", (size_t)H * NP);
    ys = load(dir, "ys.bin", (size_t)n);
    rs = load(dir, "rs.bin", (size_t)n * H);
    ps = load(dir, "ps.bin", (size_t)n * NP);
    out = calloc((size_t)n * passes * @NCOL@, sizeof(double));
    f = calloc(H, sizeof(double)); x = calloc(H, sizeof(double));
    lam = calloc(H, sizeof(double)); lo = calloc(H, sizeof(double));
    hi = calloc(H, sizeof(double)); sense = calloc(H, sizeof(int));
    for (i = 0; i < H; ++i) { lo[i] = lo_v; hi[i] = hi_v; }
    for (i = 0; i < H; ++i) {
        double t = 0.0;
        for (j = 0; j < NP; ++j) t += FV[i * NP + j] * ps[j];
        f[i] = t;
    }
    memset(&qp, 0, sizeof qp);
    qp.n = H; qp.m = H; qp.ms = H; qp.H = PV; qp.f = f; qp.A = NULL;
    qp.bupper = hi; qp.blower = lo; qp.sense = sense; qp.break_points = NULL; qp.nh = 0;
    qp.problem_type = 0;
    daqp_default_settings(&st);
    st.primal_tol = 1e-12;
    st.dual_tol = 1e-12;
    memset(&work, 0, sizeof work);
    work.settings = &st;
    if (setup_daqp(&qp, &work, NULL) < 0) {
        fprintf(stderr, "setup_daqp failed\n");
        return 3;
    }
    memset(&res, 0, sizeof res);
    res.x = x; res.lam = lam;
    for (pass = -1; pass < passes; ++pass) {       /* pass -1: warm-up, not recorded */
        int m = pass < 0 ? (warm < n ? warm : n) : n;
        @P@_init(&s);
        for (k = 0; k < m; ++k) {
            double a, b, c, uc = 0.0, ud = 0.0, tc = 0.0, td = 0.0, tds = 0.0;
            int status = 0, who, w;
            const double *p = ps + (size_t)k * NP;
#ifdef INSTR
            bench_qp_it = 0; bench_fallback = 0; bench_dual_it = 0; bench_nchol = 0;
            bench_nf_sum = 0; bench_nf_cube = 0;
#endif
            for (w = 0; w < 2; ++w) {
                who = (k & 1) ? 1 - w : w;
                if (who == 0) {
                    a = now_ns();
                    uc = @P@_step(&s, ys[k], rs + (size_t)k * H, &status);
                    b = now_ns();
                    tc = b - a;
                } else {
                    a = now_ns();
                    for (i = 0; i < H; ++i) {
                        double t = 0.0;
                        for (j = 0; j < NP; ++j) t += FV[i * NP + j] * p[j];
                        f[i] = t;
                    }
                    daqp_update_ldp(DAQP_UPDATE_v, &work, &qp);
                    b = now_ns();
                    daqp_solve(&res, &work);
                    c = now_ns();
                    td = c - a;
                    tds = c - b;
                    ud = x[0] + u_op;
                    ud = ud < u_min ? u_min : ud > u_max ? u_max : ud;
                }
            }
            if (pass >= 0) {
                double *o = out + (size_t)row * @NCOL@;
                o[0] = tc; o[1] = td; o[2] = tds; o[3] = uc; o[4] = ud; o[5] = status;
                o[6] = res.iter; o[7] = res.exitflag;
#ifdef INSTR
                o[8] = bench_qp_it; o[9] = bench_fallback; o[10] = bench_dual_it;
                o[11] = bench_nchol; o[12] = (double)bench_nf_sum;
                o[13] = (double)bench_nf_cube;
#else
                o[8] = o[9] = o[10] = o[11] = o[12] = o[13] = -1.0;
#endif
                ++row;
            }
        }
    }
    snprintf(path, sizeof path, "%s", argv[10]);
    fo = fopen(path, "wb");
    if (!fo || fwrite(out, sizeof(double), (size_t)row * @NCOL@, fo) != (size_t)row * @NCOL@) {
        fprintf(stderr, "cannot write %s\n", path);
        return 2;
    }
    fclose(fo);
    return 0;
}
"""

# the instrumentation of a copy of the export (this harness only): alternatives of (pattern,
# replacement), the first that matches applies; none matching leaves its counter at 0.
# nf_sum / nf_cube: the Cholesky rows computed / the sum of their cubic cost (nf^3 - j0^3
# where the leading j0 rows are kept)
INSTRUMENT = (
    ((r"(if \()(qp_box\(HU, PV, q, lo, hi, s->key, v\) == 0\))",
      r"\1(bench_qp_it = qp_box(HU, PV, q, lo, hi, s->key, v)) == 0)"),),
    ((r"\nprimal:\n", "\nprimal:\n    bench_fallback = 1;\n"),),
    ((r"(\n\s*)(it2 = qp_dual\(n, 2 \* n, P, q, A, b, v, W, &nw\);)",
      r"\1\2\1bench_dual_it = it2;"),),
    ((r"(\n\s*)(if \(nf > 0 && !qp_chol_sub\()",
      r"\1bench_nchol += nf > 0; bench_nf_sum += nf; bench_nf_cube += (long)nf * nf * nf;\1\2"),
     (r"(\n\s*)(if \(nf > 0 && !qp_chol_rows\()",
      r"\1bench_nchol += nf > j0; bench_nf_sum += nf - j0; "
      r"bench_nf_cube += (long)nf * nf * nf - (long)j0 * j0 * j0;\1\2")),
)
INSTR_GLOBALS = ("int bench_qp_it, bench_fallback, bench_dual_it, bench_nchol;\n"
                 "long bench_nf_sum, bench_nf_cube;\n")


def daqp_sources(given: str | None, work: Path) -> tuple[Path | None, str]:
    """``(csrc directory, version)`` of DAQP's C (``--daqp-src`` or the installed version)."""
    try:
        ver = metadata.version("daqp")
    except metadata.PackageNotFoundError:
        ver = "?"
    cands = []
    if given:
        g = Path(given)
        cands += [g / "csrc", g]
    else:
        dl = work / "daqp_dl"
        res = subprocess.run([sys.executable, "-m", "pip", "download", f"daqp=={ver}",
                              "--no-binary", ":all:", "--no-deps", "-d", str(dl)],
                             capture_output=True, text=True, check=False)
        for tgz in dl.glob("daqp-*.tar.gz") if res.returncode == 0 else ():
            with tarfile.open(tgz) as t:
                t.extractall(work / "daqp_src", filter="data")
        cands += sorted((work / "daqp_src").glob("daqp-*/csrc"))
    for c in cands:
        if (c / "include" / "api.h").is_file() and (c / "src" / "daqp.c").is_file():
            return c, ver
    return None, ver


def instrument(src: str) -> tuple[str, list[str]]:
    """The export's C with the counters of :data:`INSTRUMENT`; the patterns not found."""
    missing = []
    for alternatives in INSTRUMENT:
        for pat, rep in alternatives:
            src, k = re.subn(pat, rep, src, count=1)
            if k:
                break
        else:
            missing.append(alternatives[0][0])
    first = src.index("\nstatic ")
    return src[:first] + "\n" + INSTR_GLOBALS + src[first:], missing


def reference(kind: str, n: int, Ts: float) -> np.ndarray:
    if kind == "saturated":
        return 95.0 + 25.0 * np.sin(2 * np.pi * 0.2 * Ts * np.arange(n))
    return reference_signal(n, Ts, 0)


def record(ctrl, n: int, ref_kind: str):
    """Closed loop of ``ctrl`` on the rig: measurements, previews, parameter vectors, u."""
    H = ctrl.Hp
    rig = mm.VirtualRig(load_kg=3.5, Ts=ctrl.Ts, seed=0)
    m = rig.reset()
    ref = reference(ref_kind, n + H + 1, ctrl.Ts)
    ys, rs = np.empty(n), np.empty((n, H))
    ps, us = np.empty((n, ctrl.layout.n_p)), np.empty(n)
    for k in range(n):
        ys[k] = m.displacement
        rs[k] = ref[k + 1: k + 1 + H]
        us[k] = ctrl.step(ys[k], rs[k])
        ps[k] = ctrl.last_parameters
        m = rig.step(us[k])
    return ys, rs, ps, us


def build(cc: str, d: Path, name: str, csrc: Path, odir: Path, daqp_flags: tuple[str, ...],
          instr: bool) -> Path:
    """Compile the harness with the export (instrumented copy if ``instr``) and DAQP (its
    objects in ``odir``, built once per run)."""
    objs = []
    bdir = d / ("instr" if instr else "plain")
    bdir.mkdir(exist_ok=True)
    odir.mkdir(exist_ok=True)
    for c in sorted((csrc / "src").glob("*.c")):
        o = odir / f"daqp_{c.stem}.o"
        if not o.exists():
            subprocess.run([cc, *daqp_flags, "-I", str(csrc / "include"), "-c", str(c),
                            "-o", str(o)], check=True, capture_output=True, text=True)
        objs.append(o)
    src = d / f"{name}.c"
    flags = [*CFLAGS, "-fPIC"]
    if instr:
        text, missing = instrument(src.read_text())
        for pat in missing:
            print(f"  (instrumentation: pattern {pat!r} not in the C; its counter stays 0)")
        src = bdir / f"{name}_instr.c"
        src.write_text(text)
        flags = [f for f in flags if f != "-Werror"]
    subprocess.run([cc, *flags, "-I", str(d), "-c", str(src), "-o", str(bdir / "ctrl.o")],
                   check=True, capture_output=True, text=True)
    h = bdir / "harness.c"
    h.write_text(HARNESS.replace("@P@", name).replace("@NCOL@", str(len(COLS))))
    hflags = [f for f in CFLAGS if f not in ("-Werror", "-pedantic")] + ["-fPIC"]
    if instr:
        hflags.append("-DINSTR")
    exe = bdir / "bench"
    subprocess.run([cc, *hflags, "-I", str(d), "-I", str(csrc / "include"), str(h),
                    str(bdir / "ctrl.o"), *map(str, objs), "-o", str(exe), "-lm"],
                   check=True, capture_output=True, text=True)
    return exe


def run_case(H: int, ref: str, args, csrc: Path, cc: str, d: Path) -> dict[str, np.ndarray]:
    ctrl = mm.configs.resolve("MPC", Hp=H, solver="active-set").build()
    law = ctrl.law
    Pv, Fv = input_space_qp(law.qp.P, law.qp.Fq, law.layout.iu)
    ys, rs, ps, us = record(ctrl, args.steps, ref)
    cd = d / f"h{H}_{ref}"
    name = f"m{H}"
    mm.codegen.export(mm.configs.resolve("MPC", Hp=H, solver="active-set").build(), cd,
                      name=name)
    for fname, a in (("PV", Pv), ("FV", Fv), ("ys", ys), ("rs", rs), ("ps", ps)):
        np.ascontiguousarray(a, dtype=np.float64).tofile(cd / f"{fname}.bin")
    flags = DAQP_OWN_FLAGS if args.daqp_own_flags else DAQP_FLAGS
    out = {}
    for instr in (False, True):
        exe = build(cc, cd, name, csrc, d / "daqp_obj", flags, instr)
        o = cd / f"out_{int(instr)}.bin"
        passes = args.passes if not instr else 1
        subprocess.run([str(exe), str(cd), str(args.steps), str(H), str(ps.shape[1]),
                        str(passes), str(args.warm), repr(ctrl.u_op), repr(ctrl.u_min),
                        repr(ctrl.u_max), str(o)], check=True)
        a = np.fromfile(o).reshape(-1, len(COLS))
        out["instr" if instr else "plain"] = a
    out["u_py"] = us
    return out


def summarize(res: Results, H: int, ref: str, out: dict[str, np.ndarray], args) -> dict[str, float]:
    a, b = out["plain"], out["instr"]
    col = {c: i for i, c in enumerate(COLS)}
    n = args.steps
    tc, td, tds = a[:, col["t_c"]] / 1e3, a[:, col["t_d"]] / 1e3, a[:, col["t_d_solve"]] / 1e3
    du = float(np.max(np.abs(a[:, col["u_c"]] - a[:, col["u_d"]])))
    du_py = float(np.max(np.abs(a[:n, col["u_c"]] - out["u_py"])))
    status = a[:, col["status"]]
    # per step counters (the instrumented pass), repeated over the timed passes
    reps = a.shape[0] // n
    it = np.tile(b[:, col["qp_it"]], reps)
    fb = np.tile(b[:, col["fallback"]], reps)
    nchol = np.tile(b[:, col["n_chol"]], reps)
    nfc = np.tile(b[:, col["nf_cube"]], reps)
    d_it = a[:, col["d_iter"]]
    solved = status == 4
    same_path = bool(np.array_equal(b[:, col["status"]], a[:n, col["status"]]))
    q99 = np.percentile(tc, 99)
    tail = tc >= q99
    lab = f"H {H} {ref}"
    print(f"\n{lab} ({n} steps x {reps} passes): "
          f"max |u_C - u_DAQP| {du:.2g} V, |u_C - u_Py| {du_py:.2g} V, "
          f"DAQP exit flags {sorted(set(a[:, col['d_flag']].astype(int).tolist()))}")
    print(f"  {'':24s} {'median':>8s} {'p99':>8s} {'max':>8s}  [us]")
    for nm, t in (("exported C step", tc), ("DAQP f + update + solve", td),
                  ("DAQP solve alone", tds)):
        print(f"  {nm:24s} {np.median(t):8.3f} {np.percentile(t, 99):8.3f} {t.max():8.2f}")
    print(f"  ratio C / DAQP: median {np.median(tc) / np.median(td):.2f}, "
          f"p99 {q99 / np.percentile(td, 99):.2f}")
    print(f"  C steps solving the QP {solved.mean():.1%}, fast path {(status == 3).mean():.1%}; "
          f"same path in the instrumented run: {same_path}")
    if solved.any():
        print(f"  box QP iterations (solved steps): mean {it[solved].mean():.2f}, "
              f"max {it[solved].max():.0f}; Cholesky per solve mean {nchol[solved].mean():.2f}"
              f"; fallbacks {int(fb.sum() / reps)} steps")
        print(f"  DAQP iterations: mean {d_it.mean():.2f}, max {d_it.max():.0f}")
        print(f"  the C's p99 tail (t >= {q99:.2f} us, {int(tail.sum())} samples): "
              f"QP solved {solved[tail].mean():.0%}, iterations mean {it[tail].mean():.2f} "
              f"(all solved steps {it[solved].mean():.2f}), Cholesky mean "
              f"{nchol[tail].mean():.2f}, sum nf^3 mean {nfc[tail].mean():.0f} (solved "
              f"{nfc[solved].mean():.0f}), fallbacks {fb[tail].mean():.0%}")
        print("  time by box-QP iterations (solved steps): "
              + ", ".join(f"{int(k)}: {np.median(tc[solved & (it == k)]):.2f} us "
                          f"(n {int((solved & (it == k)).sum())})"
                          for k in np.unique(it[solved])))
        print(f"  fast-path steps median {np.median(tc[status == 3]):.3f} us, solved steps "
              f"median {np.median(tc[solved]):.3f} us p99 {np.percentile(tc[solved], 99):.3f}")
    res.case(f"DAQP C {lab}", td, H=H, reference=ref,
             what="f = F_v p, daqp_update_ldp(v), daqp_solve", mean_iterations=float(d_it.mean()))
    res.case(f"DAQP C solve alone {lab}", tds, H=H, reference=ref)
    res.case(f"exported C step {lab}", tc, H=H, reference=ref,
             contender=f"DAQP C {lab}", max_abs_du_daqp_V=du, max_abs_du_python_V=du_py,
             p99_ratio=float(q99 / np.percentile(td, 99)),
             qp_fraction=float(solved.mean()),
             qp_iterations_mean=float(it[solved].mean()) if solved.any() else None,
             qp_iterations_max=float(it[solved].max()) if solved.any() else None,
             fallback_steps=int(fb.sum() / reps),
             tail_qp_iterations_mean=float(it[tail].mean()),
             tail_cholesky_mean=float(nchol[tail].mean()))
    return {"du": du}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=10_000, help="closed-loop steps recorded")
    ap.add_argument("--horizons", type=int, nargs="+", default=[5, 10, 20, 24],
                    help="Hp = Hu values (the export takes Hu <= 24)")
    ap.add_argument("--passes", type=int, default=3,
                    help="timed passes over the recording (samples pooled)")
    ap.add_argument("--warm", type=int, default=1000, help="untimed warm-up steps")
    ap.add_argument("--references", nargs="+", choices=("saturated", "thesis"),
                    default=["saturated", "thesis"])
    ap.add_argument("--daqp-src", default=None, metavar="DIR",
                    help="DAQP's sources (a directory with csrc/ or include/ and src/); "
                         "default: pip download of the installed version")
    ap.add_argument("--daqp-own-flags", action="store_true",
                    help="build DAQP with its wheel's flags (-O3 -fassociative-math ...)")
    add_arguments(ap, "bench_c_daqp")
    args = ap.parse_args(argv)
    if args.quick:
        args.steps, args.horizons, args.passes, args.warm = 300, [5, 20], 1, 50
        args.references = args.references[:1]
    try:
        cc = find_compiler()
    except ValueError as e:
        print(f"SKIP: {e}")
        return
    with tempfile.TemporaryDirectory() as td:
        d = Path(td)
        csrc, ver = daqp_sources(args.daqp_src, d)
        if csrc is None:
            print(f"SKIP: no DAQP C sources (daqp {ver}; pip download failed and no "
                  f"--daqp-src)")
            return
        dflags = " ".join(DAQP_OWN_FLAGS if args.daqp_own_flags else DAQP_FLAGS)
        res = Results("bench_c_daqp", args, interleaved=True,
                      note=f"one C program: the export ({' '.join(CFLAGS)} -fPIC) and DAQP "
                           f"{ver}'s csrc ({dflags}); "
                           f"clock_gettime per call, alternating which goes first")
        res.doc["daqp_sources"] = str(args.daqp_src or f"pip download daqp=={ver}")
        print(f"daqp {ver} C from {args.daqp_src or 'pip download'}; compiler {cc}; export "
              f"flags {' '.join(CFLAGS)} -fPIC")
        for ref in args.references:
            for H in args.horizons:
                summarize(res, H, ref, run_case(H, ref, args, csrc, cc, d), args)
    res.write()


if __name__ == "__main__":
    main()

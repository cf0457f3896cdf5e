"""The ``epahrs`` command line."""

from __future__ import annotations

import argparse
import os
import sys


def _demo(args):
    from .evaluation.demo import format_tables, run_demo
    from .outputs import write_json

    results = run_demo(args.out, show_progress=not args.quiet)
    print(format_tables(results))
    print(f"\nplots: {', '.join(e['plot'] for e in results['scenarios'].values())}")
    if args.json:
        write_json(results, args.json)
        print(f"json: {args.json}")
    return 0


def _model(args):
    """The model of ``--model FILE.py:NAME``, or ``None`` for the built-in one."""
    if not getattr(args, "model", None):
        return None
    from .toolkit.files import load_model

    return load_model(args.model)


def _model_params(args, model):
    from .toolkit.files import parse_params

    return parse_params(model, getattr(args, "param", None))


def _model_or_builtin(args):
    """The model of ``--model``, else the built-in one (``epahrs/models/default.py``;
    ``--step generic``: without its registered closed form)."""
    model = _model(args)
    step = getattr(args, "step", "closed_form")
    if model is not None:
        if step != "closed_form":
            raise ValueError("--step chooses the built-in model's step; a model from --model has its own")
        return model
    from .models.default import make

    return make(closed_form=step == "closed_form")[0]


def _generate(args):
    from .toolkit.codegen import generate

    model = _model_or_builtin(args)
    files = generate(model, args.out)
    print(f"wrote {len(files)} files of the model {model.name} into {args.out}/")
    if not args.model:
        from .codegen.torque import generate_torque

        files = generate_torque(args.torque_out)
        print(f"wrote {len(files)} files of the torque estimator into {args.torque_out}/")
    return 0


def _compare_model(args, model):
    """``epahrs compare``: the model's C (the built-in's, ``generated_c/``, without
    ``--model``) against its IPOPT reference and its Python run."""
    from .outputs import write_json
    from .toolkit.compare import compare_model, format_comparison

    log = None
    if args.input:
        from .evaluation.data import read_log

        log = read_log(args.input, frame=args.frame)
    r = compare_model(model, args.scenario, args.real, args.config, args.samples, params=_model_params(args, model),
                      log=log)
    where = f"{log.name}, frame {log.frame}" if log else f"{args.scenario}, preset {args.config}"
    print(format_comparison(r, where))
    if args.json:
        write_json(r, args.json)
    return 0 if r["ok"] else 1


def _compare(args):
    return _compare_model(args, _model_or_builtin(args))


def _perf(args):
    from .codegen.perf import format_figures, measure
    from .outputs import write_json

    if args.profile:
        return _perf_profile(args)
    if args.batch:
        return _perf_batch(args)
    if args.model and args.data:
        raise ValueError("--data compares the built-in model with IPOPT on BROAD; leave out --model")
    model = _model_or_builtin(args)
    progress = None if args.quiet else (lambda what: print(f"  {what}", file=sys.stderr))
    r = measure(model, broad_dir=args.data, progress=progress)

    step = "" if args.model else f", {args.step.replace('_', ' ')} step"
    print(format_figures(r, f"one {model.name}_update of the model {model.name} (tracking, paper-sim samples{step}; "
                            "see epahrs/codegen/perf.py):"))
    if args.json:
        write_json(r, args.json)
    return 0


def _perf_batch(args):
    from .codegen.perf import batch_figures, format_batch
    from .outputs import write_json

    r = batch_figures(args.batch, progress=None if args.quiet else (lambda what: print(f"  {what}", file=sys.stderr)))
    print(format_batch(r))
    if args.json:
        write_json(r, args.json)
    return 0


def _perf_profile(args):
    from .codegen.perf import arm_profile, format_profile, fresh_generated_c
    from .outputs import write_json

    model = _model_or_builtin(args)
    with fresh_generated_c(model) as gen:
        r = arm_profile(gen, args.profile)
    print(format_profile(r, args.profile, model.name))
    if args.json:
        write_json(r, args.json)
    return 0


def _library(args, tmp):
    """The folder of the C library to fuzz or run long: ``--model``'s, generated into
    ``tmp``, or None for the built-in model's ``generated_c/``."""
    model = _model(args)
    if model is None:
        return None
    from .toolkit.codegen import generate

    gen = os.path.join(tmp, model.name)
    generate(model, gen, examples=False)
    return gen


def _fuzz(args):
    import tempfile

    from .codegen import robustness
    from .outputs import write_json

    with tempfile.TemporaryDirectory() as tmp:
        gen = _library(args, tmp)
        if args.libfuzzer:
            r = robustness.libfuzzer(args.libfuzzer, args.real, gen=gen)
        else:
            r = robustness.fuzz(args.execs, args.seed, args.real, gen=gen)
    print(robustness.format_fuzz(r))
    if args.json:
        write_json(r, args.json)
    return 0


def _longrun(args):
    import tempfile

    from .codegen import robustness
    from .outputs import write_json

    with tempfile.TemporaryDirectory() as tmp:
        r = robustness.longrun(args.updates, args.real, args.seed, gen=_library(args, tmp))
    print(robustness.format_longrun(r))
    if args.json:
        write_json(r, args.json)
    return 0


def _torque(args):
    from .codegen.loader import c_compiler_available
    from .evaluation import plots
    from .evaluation.torque import evaluate, format_figures
    from .outputs import write_json
    from .symbolic.torque import default_estimator

    baked = default_estimator()
    c_runs = None
    if (args.m in (None, baked.m)) and args.p == baked.p and c_compiler_available():
        from .codegen.loader import CTorqueEstimator

        c_runs = {r: (lambda glz, gm, r=r: CTorqueEstimator(r).run(glz, gm)) for r in ("double", "float")}
    figures, series = evaluate(m=args.m, p=args.p, c_runs=c_runs)
    print(format_figures(figures, c_ran=bool(c_runs)))
    if args.plot:
        os.makedirs(args.plot, exist_ok=True)
        print(f"  plot: {plots.torque_figure(series, figures, os.path.join(args.plot, 'torque.png'))}")
    if args.json:
        write_json(figures, args.json)
    return 0


def _run(args):
    from tqdm import tqdm

    from .config import preset
    from .evaluation.bench import run_ours, score, write_estimates_csv
    from .outputs import check_writable
    from .evaluation.data import read_log

    from .evaluation.columns import parse_mapping

    topics = None
    if args.topics:
        topics = tuple(p.strip() or None for p in args.topics.split(","))
        if len(topics) != 2:
            raise ValueError(f"--topics: expected IMU,MAG, got {args.topics!r}")
    log = read_log(args.input, args.format, args.frame, parse_mapping(args.columns, "--columns"),
                   parse_mapping(args.units, "--units"), topics)
    model = _model(args)
    config = preset(args.preset, **{"frame": args.frame, **_model_params(args, None)}) if model is None else None
    output = args.output or f"{log.name}.est.csv"
    kind = output_kind(output)
    if kind == "csv":
        check_writable(output)
    elif os.path.exists(output):
        raise ValueError(f"{output}: exists; a bag is written only to a new path")
    bar = tqdm(total=len(log), unit="sample", desc=log.name, leave=False, delay=1.0)
    last = [0]

    def progress(k):
        bar.update(k - last[0])
        last[0] = k

    if model is None:
        x, bias, report = run_ours(log, config, args.engine, args.real, progress=progress)
        q, what = x[:, :4], f"{args.preset} preset"
    else:
        from .toolkit.logs import report as refusals, run_model_log, write_model_csv

        params = _model_params(args, model)
        x, bridged, skipped = run_model_log(model, log, args.engine, args.real, params, progress)
        q, what = x[:, model.slices()[model.quaternion_block.name]], f"model {model.name}"
        report = refusals(model, log, x, bridged, skipped, params)
    bar.close()
    if kind == "csv":
        if model is None:
            write_estimates_csv(output, log.t, x, bias)
        else:
            write_model_csv(output, model, log.t, x)
    else:
        from .evaluation.rosbag import write_bag

        write_bag(output, log.t, q)
    print(f"{log.name}: {len(log)} samples, {what}, {args.engine} engine"
          f"{' (' + args.real + ')' if args.engine == 'c' else ''}; {report}")
    if log.q_ref is not None:
        fig = score(log, q)
        print(f"  against the reference: total {fig['total_rmse_deg']:.3f}°, heading "
              f"{fig['heading_rmse_deg']:.3f}°, inclination {fig['inclination_rmse_deg']:.3f}° RMSE")
    print(f"  estimates: {os.path.abspath(output)}")
    if args.plot:
        from .evaluation import plots

        png = plots.run_figure(log.name, log.t, q, bias if model is None else None,
                               os.path.join(args.plot, f"{log.name}.png"), log.q_ref)
        print(f"  plot: {os.path.abspath(png)}")
    return 0


def output_kind(path):
    """``epahrs run``'s output by its name: ``NAME.csv`` a CSV, ``NAME.bag`` a ROS 1 bag, a
    name without extension a ROS 2 bag (a folder)."""
    ext = os.path.splitext(os.path.normpath(path))[1].lower()
    if ext in (".csv", ".bag", ""):
        return {".csv": "csv", ".bag": "bag1", "": "bag2"}[ext]
    raise ValueError(f"{path}: write estimates to NAME.csv, NAME.bag (ROS 1) or NAME (a ROS 2 bag folder)")


def _bench(args):
    from .evaluation import plots
    from .evaluation.bench import ESTIMATORS, bench, format_bench
    from .evaluation.data import broad_trials, read_broad
    from .outputs import write_json

    names = [n.strip() for n in args.estimators.split(",") if n.strip()]
    unknown = [n for n in names if n not in ESTIMATORS]
    if unknown or not names:
        raise ValueError(f"unknown estimator(s) {', '.join(unknown) or '(none given)'}; choose from {', '.join(ESTIMATORS)}")
    logs = [read_broad(p) for p in broad_trials(args.data)]
    model = _model(args)
    res = bench(logs, names, args.engine, args.real, resample=args.resample, models=(model,) if model else (),
                model_params={model.name: _model_params(args, model)} if model else None,
                changes=None if model else _model_params(args, None),
                progress=None if args.quiet else (lambda t, n: print(f"  {t}: {n}", file=sys.stderr)))
    print(format_bench(res))
    if args.json:
        write_json(res, args.json)
        print(f"json: {args.json}")
    if args.plot:
        os.makedirs(args.plot, exist_ok=True)
        print(f"plot: {plots.bench_figure(res, os.path.join(args.plot, 'bench.png'))}")
    return 0


def _tune(args):
    from .evaluation.data import broad_trials, read_broad
    from .outputs import write_json
    from .evaluation.tuning import FACTORS, GRID, sensitivity, tune

    logs = [read_broad(p) for p in broad_trials(args.data)]

    def show(row):
        changes = "  ".join(f"{n}={row[n]:g}" for n in row if n not in ("by_factor", "mean_total_deg",
                                                                           "worst_total_deg")) or "default"
        totals = "  ".join(f"K={k} {v['total_rmse_deg']:.3f}°" for k, v in row["by_factor"].items())
        print(f"  {changes:<48} {totals}   mean {row['mean_total_deg']:.3f}°", flush=True)

    print(f"mean total RMSE on {len(logs)} trials, resampled by K = {', '.join(map(str, FACTORS))}:")
    if args.sensitivity:
        print("the default preset, then each tuned parameter x1/2 and x2:")
        rows = sensitivity(logs, progress=show)
    else:
        print("grid (" + ", ".join(f"{n} {'/'.join(f'{v:g}' for v in vals)}" for n, vals in GRID.items()) + "):")
        rows = tune(logs, progress=show)
        print("best (lowest mean over the rates):")
        show(rows[0])
    if args.json:
        write_json(rows, args.json)
    return 0


def _factor(text):
    """``--resample``: an integer >= 1."""
    try:
        k = int(text)
    except ValueError:
        k = 0
    if k < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}")
    return k


MODEL_HELP = ("a model of your own: FILE.py:NAME, a Python file that builds an epahrs.toolkit.Model "
              "(default: the built-in model)")


PARAM_HELP = ("parameters over their defaults (e.g. tau_acc=2,rest_bias=false): the preset's, or with --model "
              "the model's (e.g. huber_acc=0.1)")


def build_parser():
    from .config import PRESETS

    parser = argparse.ArgumentParser(prog="epahrs", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="run the paper's scenarios for every method: table, plots, JSON")
    demo.add_argument("--out", default="out", help="folder for the PNG plots (default: out)")
    demo.add_argument("--json", metavar="FILE", help="also write the table's figures as JSON")
    demo.add_argument("--quiet", action="store_true", help="no progress bars")
    demo.set_defaults(func=_demo)
    gen = sub.add_parser("generate", help="write a model's C library (kernels, API, harnesses, build files, "
                                          "examples): the built-in's into generated_c/")
    gen.add_argument("--out", default="generated_c", help="target folder (default: generated_c)")
    gen.add_argument("--model", metavar="FILE.py:NAME", help=MODEL_HELP)
    gen.add_argument("--step", choices=("closed_form", "generic"), default="closed_form",
                     help="the built-in model's solver step: its closed form (default, what generated_c/ holds) or "
                          "the generic Gauss-Newton of the same terms")
    gen.add_argument("--torque-out", default="generated_torque",
                     help="target folder of the torque estimator's C, written with the built-in model "
                          "(default: generated_torque)")
    gen.set_defaults(func=_generate)
    cmp_ = sub.add_parser("compare", help="build a model's generated C (the built-in's by default), run it, its "
                                          "IPOPT reference and its Python run, diff")
    cmp_.add_argument("--scenario", choices=["paper-sim", "paper-exp"], default="paper-sim")
    cmp_.add_argument("--real", choices=["double", "float"], default="double")
    cmp_.add_argument("--config", choices=list(PRESETS), default="scenarios",
                      help="preset, taken in the scenario's frame (default: scenarios)")
    cmp_.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    cmp_.add_argument("--model", metavar="FILE.py:NAME", help=MODEL_HELP)
    cmp_.add_argument("--param", metavar="NAME=VALUE,...", help=PARAM_HELP)
    cmp_.add_argument("--samples", type=int, metavar="N", help="the first N updates only (default: all)")
    cmp_.add_argument("--input", metavar="LOG", help="your own log (CSV, bag, BROAD HDF5) in place of --scenario")
    cmp_.add_argument("--frame", choices=["ENU", "NED"], default="ENU", help="with --input: its navigation frame")
    cmp_.set_defaults(func=_compare)
    perf = sub.add_parser("perf", help="instructions per update (x86, Cortex-M4F, M0) and code size")
    perf.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    perf.add_argument("--data", metavar="DIR", help="also compare with IPOPT on the BROAD trials in DIR (slow)")
    perf.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    perf.add_argument("--profile", choices=("m0", "m4f"), help="only where an update's instructions go on the target")
    perf.add_argument("--model", metavar="FILE.py:NAME", help=MODEL_HELP)
    perf.add_argument("--step", choices=("closed_form", "generic"), default="closed_form",
                      help="the built-in model's solver step (default: its closed form; generic: the AD Gauss-Newton "
                           "of the same terms)")
    perf.add_argument("--batch", type=int, metavar="SAMPLES", nargs="?", const=1_000_000,
                      help="only the cost of a long log: epahrs run on a CSV of SAMPLES (default 1000000) and "
                           "the C engine's batch calls")
    perf.set_defaults(func=_perf)
    fz = sub.add_parser("fuzz", help="fuzz the generated C (ASan+UBSan): seeded, or libFuzzer for a time")
    fz.add_argument("--execs", type=int, default=100_000, help="seeded executions (default 100000)")
    fz.add_argument("--seed", type=int, default=1)
    fz.add_argument("--real", choices=["double", "float"], default="double")
    fz.add_argument("--libfuzzer", type=int, metavar="SECONDS", help="run libFuzzer (clang) this long instead")
    fz.add_argument("--model", metavar="FILE.py:NAME", help=MODEL_HELP)
    fz.add_argument("--json", metavar="FILE")
    fz.set_defaults(func=_fuzz)
    lr = sub.add_parser("longrun", help="N updates of the generated C on a synthetic stream (stability)")
    lr.add_argument("--updates", type=int, default=10_000_000, help="default 10000000 (~9.7 h at 285.7 Hz)")
    lr.add_argument("--real", choices=["double", "float"], default="float")
    lr.add_argument("--seed", type=int, default=0)
    lr.add_argument("--model", metavar="FILE.py:NAME", help=MODEL_HELP)
    lr.add_argument("--json", metavar="FILE")
    lr.set_defaults(func=_longrun)
    torque = sub.add_parser("torque", help="driver-torque estimator (eq. 23): symbolic, python-control, C")
    torque.add_argument("--m", type=int, default=None, help="order of G_c (default: the relative degree of G)")
    torque.add_argument("--p", type=float, default=0.7, help="pole of G_c in [0, 1) (default 0.7)")
    torque.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    torque.add_argument("--plot", metavar="DIR", help="write torque.png into DIR")
    torque.set_defaults(func=_torque)
    run = sub.add_parser("run", help="run the estimator on a recorded log, write its estimates as CSV")
    run.add_argument("--input", required=True, help="a CSV log, a BROAD .hdf5 trial, or a ROS 1 (.bag) or ROS 2 "
                                                  "(folder) bag with sensor_msgs/Imu and MagneticField")
    run.add_argument("--format", choices=["broad", "csv", "bag"], help="default: from the name")
    run.add_argument("--output", help="NAME.csv, NAME.bag (ROS 1) or NAME (a ROS 2 bag folder) with a "
                                      "geometry_msgs/QuaternionStamped topic (default: NAME.est.csv)")
    run.add_argument("--topics", metavar="IMU,MAG", help="the bag's topics (default: the only one of each type)")
    run.add_argument("--frame", choices=["ENU", "NED"], default="ENU", help="navigation frame (default: ENU)")
    run.add_argument("--columns", metavar="NAME=HEADER,...",
                     help="CSV columns the header does not name, e.g. t=Time,gyr_x=GX (names: t, gyr_x..z, "
                          "acc_x..z, mag_x..z, qw..qz, movement)")
    run.add_argument("--units", metavar="SENSOR=UNIT,...",
                     help="units the header does not give, e.g. gyr=deg/s,acc=g,t=ms (default: s, rad/s, m/s^2)")
    run.add_argument("--plot", metavar="DIR", help="also write DIR/NAME.png: roll, pitch, yaw and the bias over time")
    run.add_argument("--engine", choices=["c", "python"], default="c")
    run.add_argument("--real", choices=["double", "float"], default="double")
    run.add_argument("--preset", choices=list(PRESETS), default="default",
                     help="default: tuned on real data at 48-286 Hz; scenarios: the simulated scenarios; "
                          "paper: the paper's method")
    run.add_argument("--model", metavar="FILE.py:NAME", help=MODEL_HELP)
    run.add_argument("--param", metavar="NAME=VALUE,...", help=PARAM_HELP)
    run.set_defaults(func=_run)
    from .evaluation.bench import ESTIMATORS

    bench = sub.add_parser("bench", help="BROAD benchmark: every estimator on every trial of a folder")
    bench.add_argument("--data", required=True, help="folder of BROAD .hdf5 trials")
    bench.add_argument("--estimators", default=",".join(ESTIMATORS), help="comma-separated, default: all")
    bench.add_argument("--engine", choices=["c", "python"], default="c")
    bench.add_argument("--real", choices=["double", "float"], default="double")
    bench.add_argument("--resample", type=_factor, default=1, metavar="K",
                       help="average K consecutive samples first: the trials at 1/K of their rate (default 1)")
    bench.add_argument("--json", metavar="FILE")
    bench.add_argument("--plot", metavar="DIR")
    bench.add_argument("--quiet", action="store_true")
    bench.add_argument("--model", metavar="FILE.py:NAME", help=MODEL_HELP)
    bench.add_argument("--param", metavar="NAME=VALUE,...", help=PARAM_HELP)
    bench.set_defaults(func=_bench)
    tune_ = sub.add_parser("tune", help="the search behind the default preset, on a folder of BROAD trials at "
                                        "several rates")
    tune_.add_argument("--data", required=True)
    tune_.add_argument("--sensitivity", action="store_true",
                       help="instead of the grid: the default preset with each tuned parameter x1/2 and x2")
    tune_.add_argument("--json", metavar="FILE")
    tune_.set_defaults(func=_tune)
    return parser


def main(argv=None):
    from .outputs import check_writable

    args = build_parser().parse_args(argv)
    try:
        # Output paths are checked before the work, so a typo costs no long run.
        for attr, make_dirs in (("json", True), ("output", False)):
            if getattr(args, attr, None):
                check_writable(getattr(args, attr), make_dirs)
        return args.func(args)
    except (OSError, ValueError, RuntimeError) as exc:
        print(f"epahrs {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

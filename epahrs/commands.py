"""What each ``epahrs`` command does, given its parsed arguments (``cli.py`` parses
them and dispatches here). Each returns the exit status."""

from __future__ import annotations

import os
import sys


def demo(args):
    from .evaluation.demo import format_tables, run_demo
    from .outputs import write_json

    results = run_demo(args.out, show_progress=not args.quiet, seconds=args.seconds)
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


def generate(args):
    from .codegen.generate import generate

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
    from .evaluation.compare import compare_model, format_comparison

    log = None
    if args.input:
        from .data.readers import read_log

        log = read_log(args.input, frame=args.frame)
    r = compare_model(model, args.scenario, args.real, args.config, args.samples, params=_model_params(args, model),
                      log=log)
    where = f"{log.name}, frame {log.frame}" if log else f"{args.scenario}, preset {args.config}"
    print(format_comparison(r, where))
    if args.json:
        write_json(r, args.json)
    return 0 if r["ok"] else 1


def compare(args):
    return _compare_model(args, _model_or_builtin(args))


def perf(args):
    from .evaluation.perf import format_figures, measure
    from .outputs import write_json

    if args.profile:
        return perf_profile(args)
    if args.batch:
        return perf_batch(args)
    if args.model and args.data:
        raise ValueError("--data compares the built-in model with IPOPT on BROAD; leave out --model")
    model = _model_or_builtin(args)
    progress = None if args.quiet else (lambda what: print(f"  {what}", file=sys.stderr))
    r = measure(model, broad_dir=args.data, progress=progress, samples=args.samples)

    step = "" if args.model else f", {args.step.replace('_', ' ')} step"
    print(format_figures(r, f"one {model.name}_update of the model {model.name} (tracking, paper-sim samples{step}; "
                            "see epahrs/evaluation/perf.py):"))
    if args.json:
        write_json(r, args.json)
    return 0


def perf_batch(args):
    from .evaluation.perf import batch_figures, format_batch
    from .outputs import write_json

    r = batch_figures(args.batch, progress=None if args.quiet else (lambda what: print(f"  {what}", file=sys.stderr)))
    print(format_batch(r))
    if args.json:
        write_json(r, args.json)
    return 0


def perf_profile(args):
    from .evaluation.perf import arm_profile, format_profile, fresh_generated_c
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
    from .codegen.generate import generate

    gen = os.path.join(tmp, model.name)
    generate(model, gen, examples=False)
    return gen


def fuzz(args):
    import tempfile

    from .evaluation import robustness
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


def longrun(args):
    import tempfile

    from .evaluation import robustness
    from .outputs import write_json

    with tempfile.TemporaryDirectory() as tmp:
        r = robustness.longrun(args.updates, args.real, args.seed, gen=_library(args, tmp))
    print(robustness.format_longrun(r))
    if args.json:
        write_json(r, args.json)
    return 0


def torque(args):
    from .codegen.build import c_compiler_available
    from .evaluation import plots
    from .evaluation.torque import evaluate, format_figures
    from .outputs import write_json
    from .symbolic.torque import default_estimator

    baked = default_estimator()
    c_runs = None
    if (args.m in (None, baked.m)) and args.p == baked.p and c_compiler_available():
        from .engines.clib import CTorqueEstimator

        c_runs = {r: (lambda glz, gm, r=r: CTorqueEstimator(r).run(glz, gm)) for r in ("double", "float")}
    figures, series = evaluate(m=args.m, p=args.p, c_runs=c_runs)
    print(format_figures(figures, c_ran=bool(c_runs)))
    if args.plot:
        os.makedirs(args.plot, exist_ok=True)
        print(f"  plot: {plots.torque_figure(series, figures, os.path.join(args.plot, 'torque.png'))}")
    if args.json:
        write_json(figures, args.json)
    return 0


def smooth(args):
    return run(args, smooth=True)


def run(args, smooth=False):
    from tqdm import tqdm

    from .evaluation.bench import score
    from .data.columns import parse_mapping
    from .data.readers import magnetometer_mode, read_log
    from .data.perturb import perturb
    from .outputs import check_writable
    from .codegen.build import build, default_source_dir
    from .data.writers import csv_groups, csv_series, write_csv
    from .engines.runs import report, run_log

    if args.input == "-":
        if smooth:
            raise ValueError("--input -: a live stream is run, not smoothed (smooth needs the whole log)")
        return run_live(args)
    topics = None
    if args.topics:
        topics = tuple(p.strip() or None for p in args.topics.split(","))
        if len(topics) != 2:
            raise ValueError(f"--topics: expected IMU,MAG, got {args.topics!r}")
    log = read_log(args.input, args.format, args.frame, parse_mapping(args.columns, "--columns"),
                   parse_mapping(args.units, "--units"), topics, args.strict_time)
    if args.no_mag:
        log = perturb(log, "nomag")
    model, params, paper = _run_model(args)
    output = args.output or f"{log.name}.est.csv"
    kind = output_kind(output)
    if _write(args) is not None:
        if kind != "csv":
            raise ValueError("--write chooses a CSV's columns; a bag gets the quaternion topic")
        csv_groups(model, _write(args))  # an unknown group refused before the run
    if kind == "csv":
        check_writable(output)
    elif os.path.exists(output):
        raise ValueError(f"{output}: exists; a bag is written only to a new path")
    bar = tqdm(total=None if smooth else len(log), unit="step" if smooth else "sample", desc=log.name, leave=False,
               delay=1.0)
    last = [0]

    def progress(k):
        bar.update(k - last[0])
        last[0] = k

    lib = build(model, args.real, default_source_dir()) if args.model is None and not paper and args.engine == "c" \
        else None
    if smooth:
        from .engines.runs import smooth_log

        def iteration(it, cost, step):  # the smoother's Gauss-Newton (its own problem, then its richer model's)
            bar.update(1)
            bar.set_postfix_str(f"Gauss-Newton step {it}, largest {step:.1e}")

        x, signals, outcome, _ = smooth_log(model, log, args.engine, args.real, params, iteration,
                                            series=csv_series(model), lib=lib, window=args.window)
    else:
        x, signals, outcome = run_log(model, log, args.engine, args.real, params, progress, csv_series(model), lib)
    bar.close()
    q = x[:, model.slices()[model.quaternion_block.name]]
    if kind == "csv":
        write_csv(output, model, log.t, x, signals, _write(args))
    else:
        from .data.rosbag import write_bag

        write_bag(output, log.t, q, log.gyr, log.acc)
    what = f"{args.preset} preset" if args.model is None else f"model {model.name}"
    what += ", smoothed (the whole log)" if smooth else ""
    print(f"{log.name}: {len(log)} samples, {magnetometer_mode(log)}, {what}, {args.engine} engine"
          f"{' (' + args.real + ')' if args.engine == 'c' else ''}; {report(model, log, x, outcome, params)}")
    if log.time_report is not None and (log.time_report.fused or log.time_report.identical or log.time_report.back
                                        or log.time_report.gaps):
        print(f"  time stamps: {log.time_report}")
    if log.q_ref is not None:
        fig = score(log, q)
        print(f"  against the reference: total {fig['total_rmse_deg']:.3f}°, heading "
              f"{fig['heading_rmse_deg']:.3f}°, inclination {fig['inclination_rmse_deg']:.3f}° RMSE")
    print(f"  estimates: {os.path.abspath(output)}")
    if args.plot:
        from .evaluation import plots

        png = plots.run_figure(log.name, log.t, q, signals.get("bias"),
                               os.path.join(args.plot, f"{log.name}.png"), log.q_ref, signals.get("mag_cal_state"))
        print(f"  plot: {os.path.abspath(png)}")
    return 0


def _write(args):
    """``--write``'s groups, or ``None`` (all)."""
    text = getattr(args, "write", None)
    return None if text is None else [n.strip() for n in text.split(",") if n.strip()]


def _run_model(args):
    """``(model, params, paper)`` of ``run`` and ``smooth``: ``--model`` or the built-in
    (the paper preset's own model), the preset's and ``--param``'s values."""
    model = _model_or_builtin(args)
    paper = args.model is None and args.preset == "paper"
    if paper:  # the paper's joint estimate of tilt and acceleration: a model of its own
        from .models.default import paper_model as model
    if args.preset != "default" and args.preset not in model.presets:
        raise ValueError(f"--preset {args.preset}: model {model.name!r} has the presets "
                         f"{sorted(['default', *model.presets])}")
    params = {**model.presets.get(args.preset, {}), "frame": args.frame, **_model_params(args, model)}
    return model, params, paper


def run_live(args):
    """``run --input -``: CSV rows from standard input, each estimate row written (to
    ``--output``, standard output by default or ``-``) and flushed as soon as its sample
    is in; a bad row is one line on standard error, and skipped; what was done, on
    standard error at the end."""
    import functools

    import numpy as np

    from .codegen.build import build, default_source_dir
    from .data.columns import parse_mapping
    from .data.readers import stream_csv
    from .data.writers import csv_header, csv_parts, csv_series
    from .engines.runs import make_estimator, run_stream

    model, params, paper = _run_model(args)
    lib = build(model, args.real, default_source_dir()) if args.model is None and not paper and args.engine == "c" \
        else None
    est = make_estimator(model, args.engine, args.real, {"frame": args.frame, **params}, lib)
    series, write = csv_series(model), _write(args)
    header = csv_header(model, write)
    out = sys.stdout if args.output in (None, "-") else open(args.output, "w")
    row = ",".join(["%.10g"] * len(header)) + "\n"
    try:
        out.write(",".join(header) + "\n")
        out.flush()

        def emit(t, x, rows):
            block = np.column_stack([t] + csv_parts(model, x, rows, write))
            out.write((row * len(block)) % tuple(block.ravel().tolist()))
            out.flush()

        def arrived():  # what standard input has now, as soon as it has any
            while True:
                data = os.read(sys.stdin.fileno(), 1 << 16)
                if not data:
                    return
                yield data.decode("utf-8", errors="replace")

        warn = functools.partial(print, file=sys.stderr, flush=True)
        batches = stream_csv(arrived(), "stdin", parse_mapping(args.columns, "--columns"),
                             parse_mapping(args.units, "--units"), warn)
        counts = run_stream(est, batches, emit, series)
    finally:
        if out is not sys.stdout:
            out.close()
    print(f"stdin: {counts['updated']} updated, {counts['bridged']} bridged, {counts['skipped']} skipped, "
          f"{counts['before_start']} rows before the start", file=sys.stderr)
    return 0


def output_kind(path):
    """``epahrs run``'s output by its name: ``NAME.csv`` a CSV, ``NAME.bag`` a ROS 1 bag, a
    name without extension a ROS 2 bag (a folder)."""
    ext = os.path.splitext(os.path.normpath(path))[1].lower()
    if ext in (".csv", ".bag", ""):
        return {".csv": "csv", ".bag": "bag1", "": "bag2"}[ext]
    raise ValueError(f"{path}: write estimates to NAME.csv, NAME.bag (ROS 1) or NAME (a ROS 2 bag folder)")


def bench(args):
    from .evaluation import plots
    from .evaluation.bench import KNOWN, SMOOTHERS, bench, format_bench, format_cases
    from .data.readers import broad_trials, read_broad, trial_formats
    from .data.perturb import perturbation_cases
    from .outputs import write_json

    names = [n.strip() for n in args.estimators.split(",") if n.strip()]
    if args.smooth:  # the smoothers beside the filters they smooth
        if args.acceleration:
            raise ValueError("--smooth and --acceleration: choose one")
        names = ["epahrs", SMOOTHERS[0], "vqf", SMOOTHERS[1]]
    unknown = [n for n in names if n not in KNOWN]
    if unknown or not names:
        raise ValueError(f"unknown estimator(s) {', '.join(unknown) or '(none given)'}; choose from {', '.join(KNOWN)}")
    paths = broad_trials(args.data)
    print(f"{args.data}: {len(paths)} trials, {trial_formats(paths)}")
    logs = [read_broad(p) for p in paths]
    if args.acceleration:
        return _bench_acceleration(args, logs, names)
    model = _model(args)
    if args.no_mag and args.perturb not in (None, "nomag"):
        raise ValueError(f"--no-mag and --perturb {args.perturb}: choose one")
    cases = perturbation_cases("nomag" if args.no_mag else args.perturb)
    results = {}
    for case in cases:
        results[case] = res = bench(
            logs, names, args.engine, args.real, resample=args.resample, models=(model,) if model else (),
            perturbation=case, model_params={model.name: _model_params(args, model)} if model else None,
            changes=None if model else _model_params(args, None),
            progress=None if args.quiet else (lambda t, n: print(f"  {t}: {n}", file=sys.stderr)))
        print(format_bench(res) + ("\n" if len(cases) > 1 else ""))
    if len(cases) > 1:
        print(format_cases(results))
    if args.json:
        write_json(res if len(cases) == 1 else {str(c): r for c, r in results.items()}, args.json)
        print(f"json: {args.json}")
    if args.plot:
        os.makedirs(args.plot, exist_ok=True)
        for case, res in results.items():
            name = "bench.png" if len(cases) == 1 else f"bench_{str(case).replace(':', '').replace('+', '_')}.png"
            print(f"plot: {plots.bench_figure(res, os.path.join(args.plot, name))}")
    return 0


def _bench_acceleration(args, logs, names):
    from .evaluation.bench import acceleration_bench, format_acceleration
    from .outputs import write_json

    given = [flag for flag, on in (("--model", args.model), ("--perturb", args.perturb), ("--no-mag", args.no_mag),
                                   ("--plot", args.plot), ("--param", args.param)) if on]
    if given:
        raise ValueError(f"--acceleration scores the estimators as they are: leave out {', '.join(given)}")
    res = acceleration_bench(logs, names, args.engine, args.real, resample=args.resample,
                             progress=None if args.quiet else (lambda t, n: print(f"  {t}: {n}", file=sys.stderr)))
    print(format_acceleration(res))
    if args.json:
        write_json(res, args.json)
        print(f"json: {args.json}")
    return 0


def tune(args):
    from .data.readers import broad_trials, read_broad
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

"""The ``epahrs`` command line."""

from __future__ import annotations

import argparse
import sys

from . import commands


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
    from .data.perturb import MAGNETIC_CASES, PERTURBATIONS

    parser = argparse.ArgumentParser(prog="epahrs", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="run the paper's scenarios for every method: table, plots, JSON")
    demo.add_argument("--out", default="out", help="folder for the PNG plots (default: out)")
    demo.add_argument("--json", metavar="FILE", help="also write the table's figures as JSON")
    demo.add_argument("--quiet", action="store_true", help="no progress bars")
    demo.add_argument("--seconds", type=float, metavar="S",
                      help="each scenario cut to its first S >= 1 seconds: a quick look (default: whole, the README's)")
    demo.set_defaults(func=commands.demo)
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
    gen.set_defaults(func=commands.generate)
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
    cmp_.add_argument("--input", metavar="LOG", help="your own log (CSV, bag, BROAD HDF5 or MAT) in place of --scenario")
    cmp_.add_argument("--frame", choices=["ENU", "NED"], default="ENU", help="with --input: its navigation frame")
    cmp_.set_defaults(func=commands.compare)
    perf = sub.add_parser("perf", help="instructions per update (x86, Cortex-M4F, M0) and code size")
    perf.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    perf.add_argument("--data", metavar="DIR", help="also compare with IPOPT on the BROAD trials in DIR (slow)")
    perf.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    perf.add_argument("--samples", type=int, metavar="N",
                      help="the distance to IPOPT over each scenario's first N updates only (default: all)")
    perf.add_argument("--profile", choices=("m0", "m4f"), help="only where an update's instructions go on the target")
    perf.add_argument("--model", metavar="FILE.py:NAME", help=MODEL_HELP)
    perf.add_argument("--step", choices=("closed_form", "generic"), default="closed_form",
                      help="the built-in model's solver step (default: its closed form; generic: the AD Gauss-Newton "
                           "of the same terms)")
    perf.add_argument("--batch", type=int, metavar="SAMPLES", nargs="?", const=1_000_000,
                      help="only the cost of a long log: epahrs run on a CSV of SAMPLES (default 1000000) and "
                           "the C engine's batch calls")
    perf.set_defaults(func=commands.perf)
    fz = sub.add_parser("fuzz", help="fuzz the generated C (ASan+UBSan): seeded, or libFuzzer for a time")
    fz.add_argument("--execs", type=int, default=100_000, help="seeded executions (default 100000)")
    fz.add_argument("--seed", type=int, default=1)
    fz.add_argument("--real", choices=["double", "float"], default="double")
    fz.add_argument("--libfuzzer", type=int, metavar="SECONDS", help="run libFuzzer (clang) this long instead")
    fz.add_argument("--model", metavar="FILE.py:NAME", help=MODEL_HELP)
    fz.add_argument("--json", metavar="FILE")
    fz.set_defaults(func=commands.fuzz)
    lr = sub.add_parser("longrun", help="N updates of the generated C on a synthetic stream (stability)")
    lr.add_argument("--updates", type=int, default=10_000_000, help="default 10000000 (~9.7 h at 285.7 Hz)")
    lr.add_argument("--real", choices=["double", "float"], default="float")
    lr.add_argument("--seed", type=int, default=0)
    lr.add_argument("--model", metavar="FILE.py:NAME", help=MODEL_HELP)
    lr.add_argument("--json", metavar="FILE")
    lr.set_defaults(func=commands.longrun)
    torque = sub.add_parser("torque", help="driver-torque estimator (eq. 23): symbolic, python-control, C")
    torque.add_argument("--m", type=int, default=None, help="order of G_c (default: the relative degree of G)")
    torque.add_argument("--p", type=float, default=0.7, help="pole of G_c in [0, 1) (default 0.7)")
    torque.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    torque.add_argument("--plot", metavar="DIR", help="write torque.png into DIR")
    torque.set_defaults(func=commands.torque)
    for name, help_, func in (("run", "run the estimator on a recorded log, write its estimates as CSV", commands.run),
                              ("smooth", "smooth a recorded log (the whole log as one optimisation, any model), "
                                         "write its estimates as run does", commands.smooth)):
        run = sub.add_parser(name, help=help_)
        run.add_argument("--input", required=True, help="a CSV log (-: CSV lines from standard input, run live), a "
                                                      "BROAD .hdf5 or .mat trial, or a ROS 1 (.bag) or ROS 2 (folder) "
                                                      "bag with sensor_msgs/Imu and MagneticField")
        run.add_argument("--format", choices=["broad", "csv", "bag", "streams"],
                         help="default: from the name (streams: a folder of one CSV file per sensor)")
        run.add_argument("--output", help="NAME.csv, NAME.bag (ROS 1) or NAME (a ROS 2 bag folder) with a "
                                          "geometry_msgs/QuaternionStamped topic (default: NAME.est.csv; with --input -, "
                                          "standard output, or -)")
        run.add_argument("--topics", metavar="IMU,MAG", help="the bag's topics (default: the only one of each type)")
        run.add_argument("--write", metavar="GROUP,...",
                         help="the CSV's columns after t, by group (the built-in's: q, acceleration, bias, "
                              "mag_offset, mag_cal_state, linear, gravity; default: all)")
        run.add_argument("--strict-time", action="store_true",
                         help="refuse a log with a repeated time stamp or one that goes back (default: rows with "
                              "one stamp are fused, rows going back skipped, and run says how many)")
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
        run.add_argument("--no-mag", action="store_true", help="ignore the log's magnetometer (6D: heading from the gyro)")
        if name == "smooth":
            run.add_argument("--window", type=_factor, metavar="N",
                             help="a moving horizon of N samples (each estimate from a window ending at most N/4 "
                                  "samples after it) instead of the whole log")
        run.set_defaults(func=func)
    from .evaluation.bench import ESTIMATORS

    bench = sub.add_parser("bench", help="BROAD benchmark: every estimator on every trial of a folder")
    bench.add_argument("--data", required=True, help="folder of BROAD trials (.hdf5, .mat)")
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
    bench.add_argument("--no-mag", action="store_true", help="ignore the trials' magnetometer (= --perturb nomag)")
    bench.add_argument("--smooth", action="store_true",
                       help="the smoothers: epahrs-smooth (the whole log as one problem) and VQF's offlineVQF, "
                            "beside the filters epahrs and vqf")
    bench.add_argument("--acceleration", action="store_true",
                       help="score the inertial acceleration against the trials' optical positions instead")
    bench.add_argument("--perturb", metavar="CASE[,CASE...]",
                       help="make a case from each trial (after --resample), several separated by commas, cases "
                            "joined by + applied in turn: " + "; ".join(f"{k}: {v}" for k, v in PERTURBATIONS.items())
                            + "; magnetic: " + ",".join(MAGNETIC_CASES))
    bench.set_defaults(func=commands.bench)
    tune_ = sub.add_parser("tune", help="the search behind the default preset, on a folder of BROAD trials at "
                                        "several rates")
    tune_.add_argument("--data", required=True)
    tune_.add_argument("--sensitivity", action="store_true",
                       help="instead of the grid: the default preset with each tuned parameter x1/2 and x2")
    tune_.add_argument("--json", metavar="FILE")
    tune_.set_defaults(func=commands.tune)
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

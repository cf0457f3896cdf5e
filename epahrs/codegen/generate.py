"""``epahrs generate``: a model's C library, the built-in's ``generated_c/`` included.

``include/NAME.h`` and ``src/NAME.c`` (``NAME_config``, ``NAME_config_default`` and one
``NAME_config_<preset>`` per preset, ``NAME_config_check``, ``NAME_init``,
``NAME_init_state``, ``NAME_init_attitude``, ``NAME_update``, ``NAME_update_imu``,
``NAME_propagate``, one
``NAME_get_<block>`` per state block and per signal, one ``NAME_get_<output>(state,
config, out)`` per output, ``NAME_get_quaternion``,
``NAME_get_euler``, ``NAME_get_iterations``, ``NAME_strerror``; ``NAME`` the model's
name, so two models link into one program), the harnesses (CSV, fuzz, long run), the
build files and the bare-metal example, from the templates beside this module (written
with ``epahrs_`` names, ``codegen.text.c_prefixed``); the kernels in double and
float from the model's Functions (``codegen.kernels.c_sources``). Each kernel call is
written from the Function's own input and output names (:func:`kernel_call`): the
template holds no positional wiring.
"""

from __future__ import annotations

import os
import string

from ..checks import MAX_TURN
from .text import (c_prefixed, c_value, config_checks, config_declarations, fuzz_preset_switch, fuzz_state_finite,
                   write_tree)
from .cortex_m import samples_header
from .kernels import REALS, c_sources, libm_functions, work_sizes
from ..symbolic.problem import FIRST_STEP_PRIOR2
from .staging import stage

TEMPLATES = os.path.join(os.path.dirname(os.path.abspath(__file__)), "templates")
#: The C the templates share, substituted as ``$NAME_code``: the config's range check,
#: the bit-level checks.
C_PARTS = ("config_check", "real_bits", "nonzero")
#: The kernels of the C library, in the order they are written.
KERNELS = ("init", "init_state", "init_attitude", "constants", "measure", "step", "correct", "measure_imu", "step_imu",
           "correct_imu", "euler")
#: The kernels of one sample's solve (``solve.c.part``: ``solve`` and ``sample``), written
#: twice: with those of a sample with a magnetometer reading, and (``_imu``) with those
#: of one without (``codegen.staging``).
PER_SAMPLE = ("measure", "step", "correct")
SOLVES = {"": "One sample with a magnetometer reading", "_imu": "One sample without one (its own kernels)"}

#: Where each kernel input and output lives in the C API's functions: the names the
#: Functions of ``toolkit.derive`` use, and the C expression of each.
_SAMPLE = {"x_prev": "s->x", "s_prev": "s->s", "gyr": "gyr", "acc": "acc", "mag": "mag", "mag_ok": "&mag_ok",
           "dt": "&dt", "h": "s->h",
           "p": "p", "xhat": "xhat", "s": "sig", "c": "s->c", "k": "k", "w": "w"}
C_NAMES = {
    "init": {"acc": "acc", "mag": "mag", "mag_ok": "&mag_ok", "p": "p", "x": "x", "h": "h", "s": "sig"},
    "init_state": {"x": "xu", "h": "hu", "p": "p", "s": "sig"},
    "init_attitude": {"q": "qu", "h": "hu", "p": "p", "x": "x", "s": "sig"},
    "constants": {"dt": "&dt", "h": "s->h", "p": "p", "c": "s->c"},
    "measure": _SAMPLE,
    "step": {**_SAMPLE, "x": "x", "x_next": "x_next", "step2": "&step2"},
    "correct": {**_SAMPLE, "x": "x", "s_post": "s_post"},
    "euler": {"q": "q", "rpy": "rpy"},
    "propagate": {"x_prev": "s->x", "s_prev": "s->s", "gyr": "gyr", "dt": "&dt", "h": "s->h", "p": "p", "x": "x",
                  "s": "sig", "ok": "&ok"},
}


def kernel_call(fn, names, indent="    ", checked=True):
    """The C lines that call the generated kernel ``fn``: ``arg[i]``/``res[i]`` from its
    input and output names through ``names`` (``{name: C expression}``), then the call
    (a failure returns ``EPAHRS_ERR_NUMERIC`` when ``checked``)."""
    lines = []
    for what, slot, labels in (("input", "arg", fn.name_in()), ("output", "res", fn.name_out())):
        for i, label in enumerate(labels):
            if label not in names:
                raise ValueError(f"kernel {fn.name()}: no C value for its {what} {label!r}")
            lines.append(f"{slot}[{i}] = {names[label]};")
    call = f"{fn.name()}(arg, res, 0, 0, 0)"
    lines.append(f"if ({call} != 0) return EPAHRS_ERR_NUMERIC;" if checked else f"(void){call};")
    return "\n".join(indent + line for line in lines)


def _propagate_body(built):
    """The C of ``NAME_propagate``: the ``propagate`` kernel, or a refusal for a model
    that predicts from the accelerometer or magnetometer."""
    if not built.bridges:
        return ("    (void)s, (void)c, (void)gyr, (void)dt;\n"
                "    return EPAHRS_ERR_GYR; /* the predictions read the accelerometer or magnetometer */")
    return "\n".join([
        "    epahrs_real x[NX], sig[NS_ALLOC], ok;",
        "    const epahrs_real *p;",
        "    const epahrs_real *arg[KERNEL_ARG];",
        "    epahrs_real *res[KERNEL_RES];",
        "    if (!s || !c || !gyr) return EPAHRS_ERR_NULL;",
        "    if (!finite_vector(gyr, 3)) return EPAHRS_ERR_GYR;",
        "    if (!valid_dt(dt, gyr)) return EPAHRS_ERR_DT;",
        "    p = params_of(c);",
        kernel_call(built["propagate"], C_NAMES["propagate"]),
        "    if (!(ok != 0)) return EPAHRS_ERR_GYR;",
        "    if (!valid_state(x) || !finite_vector(sig, NS)) return EPAHRS_ERR_NUMERIC;",
        "    memcpy(s->x, x, sizeof s->x);",
        "    memcpy(s->s, sig, NS * sizeof *sig);",
        "    s->iterations = 0;",
        "    s->samples++;",
        "    return EPAHRS_OK;"])


def _getters(model):
    decls, defs = [], []
    for of, where in (("blocks", "x"), ("signals", "s")):
        for item, sl in zip(getattr(model, of), model.slices(of).values()):
            unit = f", {item.unit}" if item.unit else ""
            sig = f"void epahrs_get_{item.name}(const epahrs_state *state, epahrs_real {item.name}[{item.size}])"
            decls.append(f"{sig}; /* {item.doc or getattr(item, 'kind', 'signal')}{unit} */")
            defs.append(f"{sig.replace('state,', 's,')} {{\n    memcpy({item.name}, s->{where} + {sl.start}, "
                        f"{item.size} * sizeof *{item.name});\n}}")
    for out in model.outputs:
        unit = f", {out.unit}" if out.unit else ""
        sig = (f"void epahrs_get_{out.name}(const epahrs_state *state, const epahrs_config *config, "
               f"epahrs_real {out.name}[{out.size}])")
        decls.append(f"{sig}; /* {out.doc or 'output'}{unit} */")
        call = kernel_call(model.build()[f"output_{out.name}"], {"x": "s->x", "h": "s->h", "p": "p", "out": out.name},
                           checked=False)
        defs.append(f"{sig.replace('state,', 's,').replace('config,', 'c,')} {{\n    const epahrs_real *p = params_of(c);\n"
                    f"    const epahrs_real *arg[KERNEL_ARG];\n    epahrs_real *res[KERNEL_RES];\n"
                    f"{call}\n}}")
    return "\n".join(decls), "\n\n".join(defs)


def c_parts(subst):
    """``{NAME_code: text}`` of :data:`C_PARTS`, filled with ``subst``."""
    out = {}
    for name in C_PARTS:
        with open(os.path.join(TEMPLATES, f"{name}.c.part")) as fh:
            out[f"{name}_code"] = string.Template(fh.read()).substitute(subst).rstrip("\n")
    return out


def _render(template, subst):
    with open(os.path.join(TEMPLATES, template)) as fh:
        text = string.Template(fh.read()).substitute({**subst, **c_parts(subst)})
    return c_prefixed(text, subst["model_name"])


def sources(model, examples=True):
    """``{path: text}`` of the model's C library, and with ``examples`` its bare-metal
    benchmark (``examples/cortex-m/``: its samples are a simulation of ``paper-sim``,
    seconds of work the host build does not need). Kept with the model's derived
    Functions, until the model changes."""
    cache = model.derived
    if "sources" not in cache:
        cache["sources"] = _sources(model)
    files, subst = cache["sources"]
    files = dict(files)
    if examples:
        if "examples" not in cache:
            cache["examples"] = _example_sources(subst)
        files.update(cache["examples"])
    return files


def _sources(model):
    built, staged = model.build(), stage(model)
    fn_of = {k: staged[k] if k in staged.functions else built[k] for k in KERNELS}
    fns = [fn_of[k] for k in KERNELS] + ([built["propagate"]] if built.bridges else []) + \
        [built[f"output_{out.name}"] for out in model.outputs]
    files = {}
    for real in REALS:
        kernels = c_sources(f"{model.name}_kernels_{real}", fns, real)
        files.update({f"src/{k}": v for k, v in kernels.items()})
    sizes = work_sizes(files[f"src/{model.name}_kernels_double.h"])
    largest = [max(size[i] for size in sizes.values()) for i in range(4)]
    if largest[2] or largest[3]:
        raise ValueError(f"a kernel needs work arrays (iw {largest[2]}, w {largest[3]}): epahrs.c.in passes none")
    libm = sorted({"sqrt", *libm_functions(files[f"src/{model.name}_kernels_double.c"])})
    params = model.parameters
    enums, fields = config_declarations(params)
    real_ranges, int_ranges = config_checks(params)
    getter_decls, getter_defs = _getters(model)
    indent = {"step": " " * 8}
    calls = {f"call_{k}": kernel_call(fn_of[k], C_NAMES[k], indent.get(k, "    "), k != "euler")
             for k in KERNELS if k not in PER_SAMPLE and not k.endswith("_imu")}
    calls["propagate_body"] = _propagate_body(built)
    n_post = sum(size for _, size in staged.post)
    scatter, at = [], 0
    for start, size in staged.post:
        scatter.append(f"    memcpy(sig + {start}, s_post + {at}, {size} * sizeof *sig);")
        at += size
    signals = ", ".join(f"{g.name} ({g.size})" for g in model.signals) or "none"
    outputs = ", ".join(f"{o.name} ({o.size})" for o in model.outputs) or "none"
    output_list = " ".join(f"X({o.name}, {o.size})" for o in model.outputs)
    with open(os.path.join(TEMPLATES, "solve.c.part")) as fh:
        solve_part = string.Template(fh.read())
    solves = [solve_part.substitute(
        solve=f"solve{suffix}", solve_doc=doc, solve_indent=" " * len(f"static int solve{suffix}("),
        sample=f"sample{suffix}", sample_doc=doc, sample_indent=" " * len(f"static int sample{suffix}("),
        inv_first_step_prior2=repr(1 / FIRST_STEP_PRIOR2), scatter_post="\n".join(scatter),
        **{f"call_{k}": kernel_call(fn_of[k + suffix], C_NAMES[k], indent.get(k, "    ")) for k in PER_SAMPLE})
        .rstrip("\n") for suffix, doc in SOLVES.items()]
    subst = dict(
        solve_definitions="\n\n".join(solves),
        libm=", ".join(f"{f}/{f}f" for f in libm), model_name=model.name, model_doc=f": {model.doc}" if model.doc else "", nx=built.nx,
        blocks=", ".join(f"{b.name} ({b.size})" for b in model.blocks), config_enums=enums, config_fields=fields,
        ns=built.ns, ns_alloc=max(built.ns, 1), signals=signals, outputs=outputs, output_list=output_list,
        nout=sum(o.size for o in model.outputs), nc_alloc=max(staged.nc, 1), nc=staged.nc,
        bench_settings="    config.start_time = 0; /* tracking: no start-up ramp */" if any(
            par.name == "start_time" for par in params) else "",
        nk_alloc=max(staged.nk, 1), npost_alloc=max(n_post, 1),
        getter_declarations=getter_decls, getter_definitions=getter_defs, n_params=len(params), n_w=built.nw,
        terms=", ".join(t.name for t in model.terms), q_at=model.slices()[model.quaternion_block.name].start,
        kernel_arg=largest[0], kernel_res=largest[1], real_ranges=real_ranges, int_ranges=int_ranges,
        default_values="\n".join(f"    c->{p.name} = {c_value(p, p.default)};" for p in params),
        preset_declarations="".join(f"void epahrs_config_{name}(epahrs_config *config);\n"
                                    for name in model.presets),
        preset_definitions="".join(f"\nvoid epahrs_config_{name}(epahrs_config *c) {{\n" + "\n".join(
            f"    c->{p.name} = {c_value(p, values[p.name])};" for p in params) + "\n}\n"
            for name, values in model.presets.items()),
        min_iter=built.min_iterations, max_turn2=repr(MAX_TURN**2), **calls,
        preset_usage=" | ".join(f"--{name}" for name in model.presets) or "no preset",
        preset_options="\n".join(f"        }} else if (!strcmp(argv[i], \"--{name}\")) {{\n"
                                 f"            epahrs_config_{name}(&config);" for name in model.presets),
        has_bias=int(any(item.name == "bias" and item.size == 3 for item in model.blocks + model.signals)),
    )
    files[f"include/{model.name}.h"] = _render("epahrs.h.in", subst)
    files[f"src/{model.name}.c"] = _render("epahrs.c.in", subst)
    files["README.md"] = _render("README.md.in", subst)
    files["Makefile"] = _render("Makefile.in", subst)
    files["CMakeLists.txt"] = _render("CMakeLists.txt.in", subst)
    files[f"harness/{model.name}_harness.c"] = _render("epahrs_harness.c.in", subst)
    files[f"harness/{model.name}_longrun.c"] = _render("epahrs_longrun.c.in", subst)
    files[f"harness/{model.name}_fuzz.c"] = _render("epahrs_fuzz.c.in", {
        **subst, "fuzz_fields": "\n".join(f"    {{offsetof(epahrs_config, {p.name}), {int(p.whole)}}},"
                                          for p in params),
        "preset_switch": fuzz_preset_switch(["default", *model.presets]),
        "state_finite": fuzz_state_finite([("x", "EPAHRS_NX")] + ([("s", "EPAHRS_NS")] if built.ns else []))})
    return files, subst


def _example_sources(subst):
    """``examples/cortex-m/``: the bare-metal example and the benchmark ``epahrs perf``
    runs."""
    files = {"examples/cortex-m/bench.c": _render("cortex-m/bench.c.in", subst),
             "examples/cortex-m/Makefile": _render("cortex-m/Makefile.in", subst),
             "examples/cortex-m/samples.h": c_prefixed(samples_header(), subst["model_name"])}
    for name in ("main.c", "startup.c", "link.ld"):
        with open(os.path.join(TEMPLATES, "cortex-m", name)) as fh:
            files[f"examples/cortex-m/{name}"] = c_prefixed(fh.read(), subst["model_name"])
    return files


def generate(model, out_dir, examples=True):
    """Write the model's C library (``examples`` as in :func:`sources`) into
    ``out_dir`` (replaced whole if it was written by ``epahrs generate``); returns the
    paths."""
    files = sources(model, examples)
    write_tree(out_dir, files)
    return sorted(files)


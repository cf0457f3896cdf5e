"""The package's layers (DESIGN §9): every import inside ``epahrs/``, at module level or
inside a function, points to its own layer or one below. The order is written here once
(``docs/development.md`` draws it)."""

import ast
import os
import sys

#: Bottom to top; a name is a top-level module or a sub-package of ``epahrs``.
LAYERS = (
    ("parameters", "checks", "outputs"),   # the parameter table, input checks, atomic writes
    ("symbolic",),                          # pure mathematics
    ("config",),                            # the built-in model's presets
    ("data",),                              # logs in and out, the simulator
    ("toolkit",),                           # what a model is made of and derived from it
    ("models",),                            # models written with the toolkit
    ("codegen",),                           # a model to C, and C to a library
    ("engines",),                           # what runs a model
    ("evaluation",),                        # what measures
    ("commands",),                          # the command line's jobs
    ("cli",),                               # parse and dispatch
)
FLOOR = {name: k for k, names in enumerate(LAYERS) for name in names}
PACKAGE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "epahrs")


def _modules():
    for folder, _, names in sorted(os.walk(PACKAGE)):
        for name in sorted(names):
            if name.endswith(".py"):
                path = os.path.join(folder, name)
                parts = os.path.relpath(path, os.path.dirname(PACKAGE))[:-3].split(os.sep)
                yield path, parts[:-1] if parts[-1] == "__init__" else parts, parts[-1] == "__init__"


def _imports(path, parts, is_package):
    """``(line, imported module's parts)`` of every ``epahrs`` import in the file."""
    with open(path) as fh:
        tree = ast.parse(fh.read(), path)
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] == "epahrs":
                    yield node.lineno, alias.name.split(".")
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = parts if is_package else parts[:-1]
                target = base[:len(base) - node.level + 1] + (node.module.split(".") if node.module else [])
            else:
                target = (node.module or "").split(".")
            if target[0] != "epahrs":
                continue
            if len(target) == 1:  # from epahrs import X: X is the part
                for alias in node.names:
                    yield node.lineno, ["epahrs", alias.name]
            else:
                yield node.lineno, target


def upward_imports():
    """``file:line: imports X (floor a) from floor b`` for each import pointing up."""
    found = []
    for path, parts, is_package in _modules():
        if len(parts) == 1:  # the package's face, ``epahrs/__init__.py``, re-exports from the top
            continue
        here = FLOOR[parts[1]]
        for line, target in _imports(path, parts, is_package):
            if len(target) < 2:
                continue
            there = FLOOR.get(target[1])
            if there is None:
                found.append(f"{os.path.relpath(path, PACKAGE)}:{line}: imports {'.'.join(target)}, in no layer")
            elif there > here:
                found.append(f"{os.path.relpath(path, PACKAGE)}:{line}: imports {'.'.join(target)} "
                             f"({LAYERS[there][0]}, layer {there}) from layer {here} ({parts[1]})")
    return found


def test_every_part_of_the_package_is_in_a_layer():
    parts = {name[:-3] if name.endswith(".py") else name for name in os.listdir(PACKAGE)
             if (name.endswith(".py") and name != "__init__.py")
             or os.path.isfile(os.path.join(PACKAGE, name, "__init__.py"))}
    assert parts == set(FLOOR)


def test_no_import_points_up():
    assert upward_imports() == []


def test_an_upward_import_is_found(tmp_path, monkeypatch):
    """The check itself: a function-local import of a higher layer, in a copy of a
    low module, is named with its file and line."""
    path = os.path.join(PACKAGE, "toolkit", "losses.py")
    with open(path) as fh:
        text = fh.read()
    copy = tmp_path / "epahrs" / "toolkit"
    copy.mkdir(parents=True)
    (copy / "losses.py").write_text(text + "\n\ndef _up():\n    from ..engines import clib\n")
    monkeypatch.setattr(sys.modules[__name__], "PACKAGE", str(tmp_path / "epahrs"))
    found = [f for f in upward_imports() if "losses.py" in f]
    assert len(found) == 1 and "epahrs.engines" in found[0] and f":{text.count(chr(10)) + 4}:" in found[0]


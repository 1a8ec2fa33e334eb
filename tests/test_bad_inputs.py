"""A corpus of bad inputs and faults (issue 10, item 7).

Every case runs ``afc-mj`` on one bad input (a flag, a TOML field, an MJCF problem, an output
folder, a name, a size) or injects one fault (a physics fault, a failing save, SIGTERM,
SIGINT, a killed worker) and asserts what the user sees and what is left on disk:

* the exit status (``afc_mj/cli.py``: 0 done, 1 a run failed or a worker died, 2 bad input,
  130 / 143 interrupted by SIGINT / SIGTERM);
* the message: one line on stderr starting ``afc-mj: error:`` that names the file and the
  field where one applies, and no ``Traceback``;
* no partial file: no ``*.tmp`` left, every ``.npz`` present loads with numpy alone, and
  nothing at all is created for inputs refused before the run.

Inputs are generated in ``tmp_path`` from small TOML templates and copies of the bundled
MJCF files. Most cases call :func:`afc_mj.cli.main` in-process (``--jobs 1``, runs of 0.05 s,
``--no-plots``); the signal and worker cases run ``python -m afc_mj.cli`` as a subprocess.

A case marked ``xfail(strict=True)`` asserts the right behaviour and documents a bug of the
package (its reason says what happens); the mark goes once the package is fixed.
"""

from __future__ import annotations

import dataclasses
import errno
import hashlib
import json
import os
import signal
import subprocess
import sys
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from afc_mj import cli
from afc_mj.physics.mjcf import models_root
from afc_mj.run.recording import Recording

MODELS = models_root()
QUICK = ["--duration", "0.05", "--no-plots", "--jobs", "1"]


# ----------------------------------------------------------------------------- inputs

# Minimal TOML files, equivalent to the bundled ones (models/*.toml) without their comments.
# Each case edits one of them: ``(old, new)`` replaces a text that occurs exactly once.

THREE = """\
[plant]
name = "three_link_arm"
mjcf = "three_link_arm.xml"
kind = "holonomic"
joints = ["q1", "q2", "q3"]
actuators = ["tau1", "tau2", "tau3"]
free = ["q1", "q2"]
keyframe = "initial"
control_dt = 0.001

[plant.constraint]
equalities = ["circle"]
units = "mujoco"
targets = [0.95]
geometry = "measured"
project_initial = true

[task]
name = "circle_sweep"
duration = 20.0
lambda_d = [-5.0]

[task.reference]
amplitude = [0.6, 0.4]
omega = [1.0, 1.0]
phase = [0.0, 1.5707963267948966]
offset = [0.4, 1.0]

[task.disturbance]
high = [0.5, 0.25, 0.1]
low = [0.0, -0.25, -0.1]
period = 6.283185307179586

[controller]
law = "fuzzy"

[controller.gains]
p = 4.0
k0 = 40.0
k_lambda = 40.0

[controller.adaptation]
gamma = 100.0
delta = 10.0
projection = "smooth"
bounds = { ML = 1000.0, CL = 400.0, GL = 10000.0 }
"""

WHEEL = """\
[plant]
name = "wheel"
mjcf = "wheel.xml"
kind = "nonholonomic"
joints = ["x", "y", "theta", "phi"]
actuators = ["tau1", "tau2"]
free = ["theta", "phi"]
keyframe = "initial"
control_dt = 0.001
regressor = "diagonal_inertia"

[plant.contacts]
pairs = [["wheel", "ground"]]
"""

WHEEL_TASK = """\
[task]
name = "roll"
duration = 20.0

[task.reference]
amplitude = [1.0, 1.0]
omega = [1.0, 1.0]
phase = [0.0, 1.5707963267948966]
offset = [0.0, 0.0]

[task.disturbance]
high = [0.5, 0.25, -0.25, -0.5]
low = [0.0, -0.25, 0.25, 0.0]
"""

WHEEL_CTRL = """\
[controller]
law = "fuzzy"
name = "mine"

[controller.gains]
p = 2.0
k0 = 20.0

[controller.adaptation]
gamma = 10.0
projection = "hard"
bounds = { Theta = 1600.0 }
"""

ARM = """\
[plant]
name = "my_arm"
mjcf = "arm_circle.xml"
kind = "holonomic"
joints = ["q1", "q2"]
actuators = ["tau1", "tau2"]
free = ["q1"]
keyframe = "initial"
control_dt = 0.001
regressor = "two_link_arm"

[plant.constraint]
equalities = ["circle"]
units = "length_squared"
geometry = "nominal"
"""

MJCF = {"three": "three_link_arm/three_link_arm.xml", "wheel": "wheel.xml", "arm": "arm_circle.xml"}
TOML = {"three": THREE, "wheel": WHEEL, "arm": ARM}


def edited(text: str, edits) -> str:
    for old, new in edits:
        assert text.count(old) == 1, f"template edit {old!r} must match exactly once"
        text = text.replace(old, new)
    return text


@dataclass
class Inputs:
    """What a case writes into ``<tmp>/in``: ``p.toml`` from a template (``base``) with
    ``edits`` and ``extra`` appended, the template's MJCF with ``xml`` edits, and optional
    ``t.toml`` / ``c.toml`` (task and controller files)."""

    base: str = "three"
    edits: tuple = ()
    extra: str = ""
    xml: tuple = ()
    task: str | None = None
    ctrl: str | None = None
    files: dict = field(default_factory=dict)  # other files: name -> text (or bytes)

    def write(self, folder: Path) -> None:
        folder.mkdir(parents=True, exist_ok=True)
        src = MODELS / MJCF[self.base]
        (folder / src.name).write_text(edited(src.read_text(), self.xml))
        (folder / "p.toml").write_text(edited(TOML[self.base], self.edits) + self.extra)
        if self.task is not None:
            (folder / "t.toml").write_text(self.task)
        if self.ctrl is not None:
            (folder / "c.toml").write_text(self.ctrl)
        for name, text in self.files.items():
            path = folder / name
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(text) if isinstance(text, bytes) else path.write_text(text)


# ----------------------------------------------------------------------------- checks


class BadMessage(AssertionError):
    """The exit status and files are right, but the message is not the one line it must be."""


@dataclass
class Result:
    code: int | str
    out: str
    err: str


def call(argv: list[str], capsys) -> Result:
    """``afc_mj.cli.main(argv)`` in-process: its exit status (argparse's ``SystemExit`` too)
    and what it printed; an exception escaping ``main`` is what the user would see as a
    traceback, so it is appended to stderr."""
    capsys.readouterr()
    try:
        code = cli.main(argv)
    except SystemExit as exc:
        code = exc.code
    except BaseException:  # noqa: BLE001 (the point: nothing may escape main)
        captured = capsys.readouterr()
        return Result("raised", captured.out, captured.err + traceback.format_exc())
    captured = capsys.readouterr()
    return Result(code, captured.out, captured.err)


def check_message(err: str, parts=(), *, alone: bool = True) -> str:
    """The ``afc-mj: error:`` line of ``err``: exactly one, the last line, containing every
    string of ``parts``; with ``alone``, nothing else on stderr (input errors print no
    progress). Raises :class:`BadMessage`."""
    assert "Traceback" not in err, f"traceback on stderr:\n{err}"
    lines = [ln for ln in err.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ln.startswith("afc-mj: error:")]
    if len(errors) != 1 or lines[-1] != errors[0] or (alone and len(lines) != 1):
        raise BadMessage(f"expected one 'afc-mj: error:' line{' alone' if alone else ''} on "
                         f"stderr, got:\n{err}")
    missing = [p for p in parts if p not in errors[0]]
    if missing:
        raise BadMessage(f"message lacks {missing}: {errors[0]}")
    return errors[0]


def leftovers(root: Path) -> list[Path]:
    """Temporary files of interrupted writes under ``root``."""
    if not root.exists():
        return []
    return [p for p in root.rglob("*") if p.name.endswith(".tmp")
            or p.name.startswith(".afc_mj_write_test")]


def check_files(root: Path) -> list[Path]:
    """No temporary file is left and every ``.npz`` loads (with its JSON metadata)."""
    assert leftovers(root) == [], f"partial files left: {leftovers(root)}"
    npz = sorted(root.rglob("*.npz")) if root.exists() else []
    for path in npz:
        with np.load(path) as z:
            json.loads(str(z["metadata"]))
            assert "t" in z.files
    return npz


def snapshot(root: Path) -> dict[str, str]:
    """Every file and folder under ``root`` with a hash of its bytes."""
    if not root.exists():
        return {}
    return {str(p.relative_to(root)): (hashlib.sha256(p.read_bytes()).hexdigest()
                                       if p.is_file() else "dir")
            for p in sorted(root.rglob("*"))}


def _changed(before: dict, after: dict) -> list[str]:
    return sorted(k for k in set(before) | set(after) if before.get(k) != after.get(k))


def manifest(out: Path) -> dict:
    return json.loads((out / "run.json").read_text())


# ----------------------------------------------------------------------------- the corpus


@dataclass
class Case:
    """One bad input: ``argv`` (``{in}``/``{out}`` are filled in), the inputs it needs, the
    exit status, strings the message must contain (``{in}``/``{out}`` filled in too), and
    where it is refused: ``left = "nothing"`` before the output folder is touched, or
    ``"manifest"`` when the plant or controller is built (at the start of the run; see
    :data:`BUILD`). Either way ``--out`` must be left exactly as it was."""

    argv: list
    code: int = 2
    parts: tuple = ()
    inputs: Inputs | None = None
    left: str = "nothing"
    pre: object = None  # callable(out: Path) that prepares the output folder
    known: tuple = ()  # kinds of problem of a known bug (set from the table's Known)


def plant_case(inputs: Inputs, parts, *, args=(), left="nothing", code=2) -> Case:
    """``afc-mj run --plant {in}/p.toml`` (plus ``args``) on edited inputs."""
    return Case(["run", "--plant", "{in}/p.toml", *args, "--out", "{out}", *QUICK], code,
                parts, inputs, left)


def field_case(base: str, edits, field_: str, problem: str, *, extra="", xml=(),
               left="nothing", args=()) -> Case:
    """A mistake in ``p.toml``: the message names ``p.toml``, ``field_`` and ``problem``."""
    return plant_case(Inputs(base, tuple(edits), extra, tuple(xml)),
                      ("{in}/p.toml: " + field_ + ": ", problem), args=args, left=left)


def build_case(base: str, field_: str, problem: str, *, edits=(), xml=(), extra="",
               args=()) -> Case:
    """A plant that loads but does not fit its model: refused when the plant is built."""
    return field_case(base, edits, field_, problem, xml=xml, extra=extra, left="manifest",
                      args=args)


KINDS = ("status", "traceback", "message", "partial", "left")


@dataclass(frozen=True)
class Known:
    """A known bug of a case: the kinds of problem it has (:data:`KINDS`) and why. The case
    becomes ``xfail(strict=True, raises=KnownBug)``: a problem of another kind still fails."""

    reason: str
    kinds: tuple = KINDS


def known(reason: str, kinds=KINDS) -> Known:
    return Known(reason, tuple(kinds))


class KnownBug(AssertionError):
    """Every problem of a case is of a kind its :class:`Known` bug declares."""


BUILD = known("BUG: refused at the start of the run, inside run_all, after DIR/run.json "
              "(status failed) and DIR/<plant>/ were made: a refused input leaves a folder "
              "behind (or rewrites the status of an existing manifest); the specs could be "
              "built and checked before the manifest", ("left",))

ARGPARSE = ("BUG: argparse usage errors print the usage block (2-6 lines) and the prefix "
            "'afc-mj run: error:' (or a second 'usage:' line before 'afc-mj: error:'), not "
            "one 'afc-mj: error:' line")


def usage(argv, parts=()) -> tuple:
    return (Case(argv, 2, parts),)


def task_duration_case(value: str, *parts) -> Case:
    """``task.duration = value`` in p.toml, run without ``--duration``."""
    return Case(["run", "--plant", "{in}/p.toml", "--out", "{out}", "--no-plots", "--jobs", "1"],
                2, ("{in}/p.toml: ", *parts),
                Inputs("three", (("duration = 20.0", f"duration = {value}"),)))


PARTITION = "\n[controller.partition]\n"
CONSTRAINT_BLOCK = THREE[THREE.index("[plant.constraint]"):THREE.index("[task]")]
ONE_REFERENCE = "[task.reference]\namplitude = [0.6]\n\n"
REFERENCE_BLOCK = THREE[THREE.index("[task.reference]"):THREE.index("[task.disturbance]")]


def _a_file(out: Path) -> None:
    out.write_text("not a folder\n")


def _foreign(out: Path) -> None:
    out.mkdir()
    (out / "notes.txt").write_text("mine\n")


def _manifest_text(text: str):
    def pre(out: Path) -> None:
        out.mkdir()
        (out / "run.json").write_text(text)
    return pre


def _manifest_folder(out: Path) -> None:
    (out / "run.json").mkdir(parents=True)


def _example1_done(out: Path) -> None:
    assert cli.main(["run", "example1", "--out", str(out), *QUICK]) == 0


def out_case(pre, parts, *, argv=("run", "example1", "--out", "{out}", *QUICK), marks=()):
    return (Case(list(argv), 2, parts, pre=pre), *marks)


CASES: dict[str, tuple] = {
    # --- command line: flags, their values and combinations ------------------------------
    "cli-no-name-no-plant": usage(["run", "--out", "{out}"], ("NAME", "--plant")),
    "cli-name-and-plant": usage(["run", "example1", "--plant", "wheel", "--out", "{out}"],
                                ("--plant",)),
    "cli-controller-with-experiment": usage(
        ["run", "example1", "--controller", "pd", "--out", "{out}"], ("--controller",)),
    "cli-controller-with-unknown-experiment": usage(
        ["run", "nope", "--controller", "pd", "--out", "{out}"], ("--controller",)),
    "cli-task-with-experiment": usage(
        ["run", "example2", "--task", "t.toml", "--out", "{out}"], ("--task",)),
    "cli-unknown-flag": usage(["run", "example1", "--bogus", "--out", "{out}"], ("--bogus",)),
    "cli-unknown-command": usage(["simulate", "example1"], ("simulate",)),
    "cli-duration-negative": usage(["run", "example1", "--duration", "-1", "--out", "{out}"],
                                   ("--duration", "-1")),
    "cli-duration-zero": usage(["run", "example1", "--duration", "0", "--out", "{out}"],
                               ("--duration",)),
    "cli-duration-nan": usage(["run", "example1", "--duration", "nan", "--out", "{out}"],
                              ("--duration", "nan")),
    "cli-duration-inf": usage(["run", "example1", "--duration", "inf", "--out", "{out}"],
                              ("--duration", "inf")),
    "cli-duration-text": usage(["run", "example1", "--duration", "abc", "--out", "{out}"],
                               ("--duration", "abc")),
    "cli-jobs-zero": usage(["run", "example1", "--jobs", "0", "--out", "{out}"], ("--jobs",)),
    "cli-jobs-fraction": usage(["run", "example1", "--jobs", "1.5", "--out", "{out}"],
                               ("--jobs", "1.5")),
    "cli-engine-unknown": usage(["run", "example1", "--engine", "jit", "--out", "{out}"],
                                ("--engine", "jit")),
    "cli-unknown-experiment": (Case(["run", "nope", "--out", "{out}"], 2,
                                    ("nope: NAME: unknown experiment",)),),
    "cli-plant-unknown-name": (Case(["run", "--plant", "nowhere", "--out", "{out}"], 2,
                                    ("nowhere: --plant: no bundled plant",)),),
    "cli-plant-missing-file": (Case(["run", "--plant", "{in}/missing.toml", "--out", "{out}"],
                                    2, ("{in}/missing.toml: file not found",), Inputs()),),
    "cli-plant-is-a-folder": (Case(["run", "--plant", "{in}/", "--out", "{out}"], 2,
                                   ("{in}: ",), Inputs()),),
    "cli-controller-unknown-law": (Case(["run", "--plant", "wheel", "--controller", "lqr",
                                         "--out", "{out}"], 2, ("lqr: --controller: expected",)),),
    "cli-controller-missing-file": (Case(["run", "--plant", "wheel", "--controller",
                                          "{in}/nope.toml", "--out", "{out}"], 2,
                                         ("{in}/nope.toml: file not found",), Inputs()),),
    "cli-task-is-a-folder": (Case(["run", "--plant", "wheel", "--task", "{in}", "--out", "{out}"],
                                  2, ("{in}: ",), Inputs()),),
    "cli-controller-path-without-toml": (Case(["run", "--plant", "wheel", "--controller", "./pd",
                                               "--out", "{out}"], 2, ("pd: file not found",)),),
    "cli-task-missing-file": (Case(["run", "--plant", "wheel", "--task", "{in}/nope.toml",
                                    "--out", "{out}"], 2, ("{in}/nope.toml: file not found",),
                                   Inputs()),),
    "cli-task-file-without-task": (Case(["run", "--plant", "wheel", "--task", "{in}/p.toml",
                                         "--out", "{out}"], 2,
                                        ("{in}/p.toml: task: the file has no [task] table",),
                                        Inputs("wheel")),),
    "cli-controller-file-without-controller": (Case(
        ["run", "--plant", "wheel", "--controller", "{in}/p.toml", "--out", "{out}"], 2,
        ("{in}/p.toml: controller: the file has no [controller] table",), Inputs("wheel")),),
    "cli-plant-file-without-plant": (Case(["run", "--plant", "{in}/t.toml", "--out", "{out}"],
                                          2, ("{in}/t.toml: plant: the file has no [plant]",),
                                          Inputs("wheel", task=WHEEL_TASK)),),
    "cli-regressor-not-supplied": (Case(
        ["run", "--plant", "three_link_arm", "--controller", "regressor", "--out", "{out}",
         *QUICK], 2, ("three_link_arm.toml: plant.regressor: ", "supplies no regressor"),
        left="manifest"),),
    "cli-task-file-with-a-broken-plant-table": (Case(
        ["run", "--plant", "wheel", "--task", "{in}/t.toml", "--out", "{out}"], 2,
        ("{in}/t.toml: plant.kind: must be one of",),
        Inputs("wheel", task=WHEEL_TASK + '\n[plant]\nkind = "x"\n')),),
    "cli-plant-without-task": (Case(["run", "--plant", "{in}/p.toml", "--out", "{out}"], 2,
                                    ("{in}/p.toml: task: the plant file has no [task] table",),
                                    Inputs("arm")),),
    "cli-plant-without-controller": (Case(
        ["run", "--plant", "{in}/p.toml", "--task", "{in}/t.toml", "--out", "{out}"], 2,
        ("{in}/p.toml: controller: the plant file has no [controller] table",),
        Inputs("wheel", edits=(('name = "wheel"', 'name = "my_wheel"'),), task=WHEEL_TASK)),),

    # --- the TOML file itself --------------------------------------------------------------
    "toml-syntax-error": (plant_case(Inputs(extra="\n[task\n"), ("{in}/p.toml: not valid TOML",)),),
    "toml-not-utf8": (plant_case(Inputs(files={"p.toml": THREE.encode() + b"# \xff\xfe\n"}),
                                 ("{in}/p.toml: cannot read",)),),
    "toml-unknown-top-table": (plant_case(Inputs(extra="\n[plants]\nname = 'x'\n"),
                                          ("{in}/p.toml: plants: unknown field",)),),
    "toml-duplicate-key": (plant_case(Inputs(extra="\n[task.initial]\nq = [0.4, 1.4]\n"
                                                   "q = [0.4, 1.4]\n"),
                                      ("{in}/p.toml: not valid TOML",)),),

    # --- [plant] ------------------------------------------------------------------------------
    "plant-kind-unknown": (field_case("three", [('kind = "holonomic"', 'kind = "rolling"')],
                                      "plant.kind", "must be one of 'holonomic', 'nonholonomic'"),),
    "plant-kind-missing": (field_case("three", [('kind = "holonomic"\n', '')], "plant.kind",
                                      "is required"),),
    "plant-mjcf-missing-field": (field_case("three", [('mjcf = "three_link_arm.xml"\n', '')],
                                            "plant.mjcf", "is required"),),
    "plant-unknown-field": (field_case("three", [('control_dt = 0.001', 'control_dt = 0.001\n'
                                                  'timestep = 0.001')], "plant.timestep",
                                       "unknown field"),),
    "plant-joints-empty": (field_case("three", [('joints = ["q1", "q2", "q3"]', 'joints = []')],
                                      "plant.joints", "expected a non-empty list of names"),),
    "plant-joints-duplicate": (field_case("three", [('joints = ["q1", "q2", "q3"]',
                                                     'joints = ["q1", "q2", "q2"]')],
                                          "plant.joints", "each once"),),
    "plant-joints-not-strings": (field_case("three", [('joints = ["q1", "q2", "q3"]',
                                                       'joints = [1, 2, 3]')], "plant.joints",
                                            "expected a non-empty list of names"),),
    "plant-joints-a-string": (field_case("three", [('joints = ["q1", "q2", "q3"]',
                                                    'joints = "q1"')], "plant.joints",
                                         "expected a non-empty list of names"),),
    "plant-free-not-a-joint": (field_case("three", [('free = ["q1", "q2"]',
                                                     'free = ["q1", "q4"]')], "plant.free",
                                          "free coordinate 'q4' is not one of plant.joints"),),
    "plant-free-empty": (field_case("three", [('free = ["q1", "q2"]', 'free = []')],
                                    "plant.free", "expected a non-empty list of names"),),
    "plant-actuators-too-few": (field_case("three", [('actuators = ["tau1", "tau2", "tau3"]',
                                                      'actuators = ["tau1", "tau2"]')],
                                           "plant.actuators", "Theorem 3.1 needs every joint "
                                           "actuated (B invertible): 3 joints, 2 actuators"),),
    "plant-actuators-per-free": (field_case("wheel", [('actuators = ["tau1", "tau2"]',
                                                       'actuators = ["tau1"]')],
                                            "plant.actuators", "AN2 needs one actuator per free "
                                            "coordinate: 2 free, 1 actuators"),),
    "plant-control-dt-boolean": (field_case("three", [('control_dt = 0.001', 'control_dt = true')],
                                            "plant.control_dt",
                                            "expected a finite number, got True"),),
    "plant-control-dt-string": (field_case("three", [('control_dt = 0.001',
                                                      'control_dt = "0.001"')],
                                           "plant.control_dt", "expected a finite number"),),
    "plant-control-dt-negative": (field_case("three", [('control_dt = 0.001',
                                                        'control_dt = -0.001')],
                                             "plant.control_dt",
                                             "must be a positive number of seconds"),),
    "plant-control-dt-inf": (field_case("three", [('control_dt = 0.001', 'control_dt = inf')],
                                        "plant.control_dt", "expected a finite number"),),
    "plant-keyframe-boolean-true": (field_case("three", [('keyframe = "initial"',
                                                          'keyframe = true')], "plant.keyframe",
                                               "expected a non-empty string, got True"),),
    "plant-keyframe-number": (field_case("three", [('keyframe = "initial"', 'keyframe = 0')],
                                         "plant.keyframe", "expected a non-empty string, got 0"),),
    "plant-regressor-boolean": (field_case("wheel", [('regressor = "diagonal_inertia"',
                                                      'regressor = true')], "plant.regressor",
                                           "expected a non-empty string"),),
    "plant-contacts-on-holonomic": (field_case("three", [], "plant.contacts",
                                               "a holonomic plant has [plant.constraint]",
                                               extra="\n[plant.contacts]\npairs = [['a', 'b']]\n"),),
    "plant-constraint-on-nonholonomic": (field_case("wheel", [], "plant.constraint",
                                                    "a nonholonomic plant has [plant.contacts]",
                                                    extra="\n[plant.constraint]\n"
                                                          "equalities = ['c']\n"),),
    "plant-unknown-subtable": (field_case("three", [('[plant.constraint]', '[plant.other]')],
                                          "plant.other", "unknown field"),),
    "plant-constraint-missing": (field_case("three", [(CONSTRAINT_BLOCK, '')],
                                            "plant.constraint", "is required"),),
    "plant-contacts-pair-of-one": (field_case("wheel", [('pairs = [["wheel", "ground"]]',
                                                         'pairs = [["wheel"]]')],
                                              "plant.contacts.pairs",
                                              "expected a list of [wheel geom, ground geom] pairs"),),
    "plant-contacts-empty": (field_case("wheel", [('pairs = [["wheel", "ground"]]', 'pairs = []')],
                                        "plant.contacts.pairs", "expected a list of"),),
    "plant-contacts-missing-pairs": (field_case("wheel", [('pairs = [["wheel", "ground"]]', '')],
                                                "plant.contacts.pairs", "expected a list of"),),
    "plant-equalities-empty": (field_case("three", [('equalities = ["circle"]', 'equalities = []')],
                                          "plant.constraint.equalities",
                                          "expected a non-empty list of names"),),
    "plant-units-unknown": (field_case("three", [('units = "mujoco"', 'units = "furlongs"')],
                                       "plant.constraint.units",
                                       "must be one of 'mujoco', 'length_squared', got 'furlongs'"),),
    "plant-geometry-unknown": (field_case("three", [('geometry = "measured"', 'geometry = "guess"')],
                                          "plant.constraint.geometry", "must be one of"),),
    "plant-targets-count": (field_case("three", [('targets = [0.95]', 'targets = [0.95, 0.9]')],
                                       "plant.constraint.targets",
                                       "needs one value per equality (1), got 2"),),
    "plant-targets-empty": (field_case("three", [('targets = [0.95]', 'targets = []')],
                                       "plant.constraint.targets",
                                       "expected a non-empty list of numbers"),),
    "plant-project-initial-integer": (field_case("three", [('project_initial = true',
                                                            'project_initial = 1')],
                                                 "plant.constraint.project_initial",
                                                 "expected true or false, got 1"),),
    "plant-constraint-lambda-d": (field_case("three", [('project_initial = true',
                                                        'project_initial = true\nlambda_d = [1.0]')],
                                             "plant.constraint.lambda_d", "unknown field"),),

    # --- [task] ------------------------------------------------------------------------------
    "task-missing-reference": (field_case("three", [(REFERENCE_BLOCK, '')], "task.reference",
                                          "is required"),),
    "task-reference-not-a-table": (field_case("three", [(REFERENCE_BLOCK, ''), (
        'lambda_d = [-5.0]', 'lambda_d = [-5.0]\nreference = 1.0')], "task.reference",
        "must be a table, got 1.0"),),
    "task-amplitude-empty": (field_case("three", [('amplitude = [0.6, 0.4]', 'amplitude = []')],
                                        "task.reference.amplitude",
                                        "expected a non-empty list of numbers"),),
    "task-amplitude-boolean": (field_case("three", [('amplitude = [0.6, 0.4]',
                                                     'amplitude = [0.6, true]')],
                                          "task.reference.amplitude",
                                          "expected finite numbers, got True"),),
    "task-amplitude-scalar": (field_case("three", [('amplitude = [0.6, 0.4]', 'amplitude = 0.6')],
                                         "task.reference.amplitude",
                                         "expected a non-empty list of numbers"),),
    "task-amplitude-nan": (field_case("three", [('amplitude = [0.6, 0.4]',
                                                 'amplitude = [0.6, nan]')],
                                      "task.reference.amplitude", "expected finite numbers"),),
    "task-omega-length": (field_case("three", [('omega = [1.0, 1.0]', 'omega = [1.0]')],
                                     "task.reference.omega", "needs 2 values (as amplitude), got 1"),),
    "task-reference-per-free": (plant_case(Inputs("wheel", task=edited(WHEEL_TASK, [
        ("amplitude = [1.0, 1.0]\nomega = [1.0, 1.0]\nphase = [0.0, 1.5707963267948966]\n"
         "offset = [0.0, 0.0]", "amplitude = [1.0]")])), ("{in}/t.toml: task.reference: ",
        "needs one value per free coordinate of plant 'wheel' (2: ['theta', 'phi']), got 1"),
        args=("--task", "{in}/t.toml"), left="manifest"),),
    "task-disturbance-per-joint": (plant_case(Inputs("wheel", task=edited(WHEEL_TASK, [
        ("high = [0.5, 0.25, -0.25, -0.5]\nlow = [0.0, -0.25, 0.25, 0.0]",
         "high = [0.5, 0.25, -0.25]\nlow = [0.0, -0.25, 0.25]")])),
        ("{in}/t.toml: task.disturbance: ", "needs one value per joint of plant 'wheel'"),
        args=("--task", "{in}/t.toml"), left="manifest"),),
    "task-disturbance-low-length": (field_case("three", [('low = [0.0, -0.25, -0.1]',
                                                          'low = [0.0, -0.25]')],
                                               "task.disturbance.low",
                                               "needs as many values as high (3), got 2"),),
    "task-disturbance-missing-high": (field_case("three", [('high = [0.5, 0.25, 0.1]\n', '')],
                                                 "task.disturbance.high", "is required"),),
    "task-period-zero": (field_case("three", [('period = 6.283185307179586', 'period = 0')],
                                    "task.disturbance.period", "must be > 0 s, got 0"),),
    "task-period-negative": (field_case("three", [('period = 6.283185307179586', 'period = -1.0')],
                                        "task.disturbance.period", "must be > 0 s"),),
    "task-duration-boolean": (field_case("three", [('duration = 20.0', 'duration = true')],
                                         "task.duration", "expected a finite number, got True"),),
    "task-duration-zero": (field_case("three", [('duration = 20.0', 'duration = 0.0')],
                                      "task.duration", "must be a positive number of seconds"),),
    "task-window-negative": (field_case("three", [('duration = 20.0',
                                                   'duration = 20.0\nwindow = -1.0')],
                                        "task.window", "must be a positive number of seconds"),),
    "task-name-empty": (field_case("three", [('name = "circle_sweep"', 'name = ""')],
                                   "task.name", "expected a non-empty string"),),
    "task-name-path": (field_case("three", [('name = "circle_sweep"', 'name = "a/b"')],
                                  "task.name", "at most 64, no path), got 'a/b'"),),
    "task-unknown-field": (field_case("three", [('duration = 20.0', 'durration = 20.0')],
                                      "task.durration", "unknown field"),),
    "task-lambda-d-missing": (field_case("three", [('lambda_d = [-5.0]\n', '')], "task.lambda_d",
                                         "plant 'three_link_arm' is holonomic: give the desired "
                                         "multiplier", left="manifest"),),
    "task-lambda-d-rows": (field_case("three", [('lambda_d = [-5.0]', 'lambda_d = [-5.0, 1.0]')],
                                      "task.lambda_d", "has 1 constraint row(s): give one desired "
                                      "multiplier per row, got 2", left="manifest"),),
    "task-lambda-d-on-rolling": (plant_case(Inputs("wheel", task=WHEEL_TASK.replace(
        'duration = 20.0', 'duration = 20.0\nlambda_d = [1.0]')),
        ("{in}/t.toml: task.lambda_d: ", "nonholonomic: its contact force is not controlled"),
        args=("--task", "{in}/t.toml"), left="manifest"),),
    "task-surface-on-rolling": (plant_case(Inputs("wheel", task=WHEEL_TASK + (
        "\n[task.surface]\namplitude = 0.1\nomega = 1.0\n")),
        ("{in}/t.toml: task.surface: ", "plant 'wheel' has no equality surface to perturb"),
        args=("--task", "{in}/t.toml"), left="manifest"),),
    "task-surface-missing-omega": (field_case("three", [], "task.surface.omega", "is required",
                                              extra="\n[task.surface]\namplitude = 0.1\n"),),
    "task-initial-length": (field_case("three", [], "task.initial.q",
                                       "needs one value per free coordinate (2), got 1",
                                       extra="\n[task.initial]\nq = [0.4]\n"),),
    "task-initial-empty": (field_case("three", [], "task.initial.qd",
                                      "expected a non-empty list of numbers",
                                      extra="\n[task.initial]\nqd = []\n"),),
    "task-initial-unreachable": (field_case("three", [], "task.initial.q",
                                            "cannot put the initial state on the constraint",
                                            extra="\n[task.initial]\nq = [3.1, 0.0]\n",
                                            left="manifest"),),

    # --- [controller] ------------------------------------------------------------------------
    "ctrl-law-unknown": (field_case("three", [('law = "fuzzy"', 'law = "lqr"')], "controller.law",
                                    "must be one of 'fuzzy', 'pd', 'regressor', 'computed_torque', "
                                    "'sliding_mode', 'rbf', got 'lqr'"),),
    "ctrl-law-number": (field_case("three", [('law = "fuzzy"', 'law = 3')], "controller.law",
                                   "expected a non-empty string, got 3"),),
    "ctrl-name-path": (field_case("three", [('law = "fuzzy"', 'law = "fuzzy"\nname = "a/b"')],
                                  "controller.name", "at most 64, no path), got 'a/b'"),),
    "ctrl-name-dotdot": (field_case("three", [('law = "fuzzy"', 'law = "fuzzy"\nname = ".."')],
                                    "controller.name", "at most 64, no path), got '..'"),),
    "ctrl-name-empty": (field_case("three", [('law = "fuzzy"', 'law = "fuzzy"\nname = ""')],
                                   "controller.name", "expected a non-empty string"),),
    "ctrl-force-mode-unknown": (field_case("three", [('law = "fuzzy"', 'law = "fuzzy"\n'
                                                      'force_mode = "explicit"')],
                                           "controller.force_mode", "must be one of"),),
    "ctrl-gains-p-zero": (field_case("three", [('p = 4.0', 'p = 0.0')], "controller.gains.p",
                                     "must be finite and > 0, got 0.0"),),
    "ctrl-gains-p-boolean": (field_case("three", [('p = 4.0', 'p = true')], "controller.gains.p",
                                        "expected a finite number, got True"),),
    "ctrl-gains-k0-negative": (field_case("three", [('k0 = 40.0', 'k0 = -1.0')],
                                          "controller.gains.k0", "must be finite and >= 0"),),
    "ctrl-gains-k-lambda-inf": (field_case("three", [('k_lambda = 40.0', 'k_lambda = inf')],
                                           "controller.gains.k_lambda", "expected a finite number"),),
    "ctrl-gains-unknown": (field_case("three", [('k0 = 40.0', 'kd = 40.0')],
                                      "controller.gains.kd", "unknown field"),),
    "ctrl-gamma-zero": (field_case("three", [('gamma = 100.0', 'gamma = 0')],
                                   "controller.adaptation.gamma", "must be finite and > 0"),),
    "ctrl-delta-negative": (field_case("three", [('delta = 10.0', 'delta = -10.0')],
                                       "controller.adaptation.delta", "must be finite and > 0"),),
    "ctrl-projection-unknown": (field_case("three", [('projection = "smooth"',
                                                      'projection = "soft"')],
                                           "controller.adaptation.projection", "must be one of"),),
    "ctrl-bound-negative": (field_case("three", [('ML = 1000.0', 'ML = -1000.0')],
                                       "controller.adaptation.bounds.ML",
                                       "M_theta must be > 0, got -1000.0"),),
    "ctrl-bound-boolean": (field_case("three", [('ML = 1000.0', 'ML = true')],
                                      "controller.adaptation.bounds.ML",
                                      "expected a finite number, got True"),),
    "ctrl-bound-unknown-group": (field_case("three", [('ML = 1000.0', 'XL = 1000.0')],
                                            "controller.adaptation.bounds.XL", "unknown field"),),
    "ctrl-bounds-not-a-table": (field_case("three", [('bounds = { ML = 1000.0, CL = 400.0, '
                                                      'GL = 10000.0 }', 'bounds = 1000.0')],
                                           "controller.adaptation.bounds",
                                           "must be a table, got 1000.0"),),
    "ctrl-bound-missing-group": (field_case("three", [(', GL = 10000.0', '')],
                                            "controller.adaptation.bounds",
                                            "needs M_theta for group 'GL'", left="manifest"),),
    "ctrl-default-count-one": (field_case("three", [], "controller.partition."
                                          "default_position_count", "needs an integer >= 2, got 1",
                                          extra=PARTITION + "default_position_count = 1\n"),),
    "ctrl-default-count-float": (field_case("three", [], "controller.partition."
                                            "default_velocity_count", "expected an integer, got 3.0",
                                            extra=PARTITION + "default_velocity_count = 3.0\n"),),
    "ctrl-default-count-boolean": (field_case("three", [], "controller.partition."
                                              "default_position_count",
                                              "expected an integer, got True",
                                              extra=PARTITION + "default_position_count = true\n"),),
    "ctrl-range-three-values": (field_case("three", [], "controller.partition.position.q1.range",
                                           "needs [low, high], got [1.0, 2.0, 3.0]",
                                           extra=PARTITION + "position.q1 = { range = [1.0, 2.0, "
                                                             "3.0] }\nvelocity.q1 = {}\n"),),
    "ctrl-range-reversed": (field_case("three", [], "controller.partition.position.q1.range",
                                       "needs [low, high] with low < high, got [1.0, -1.0]",
                                       extra=PARTITION + "position.q1 = { range = [1.0, -1.0] }\n"
                                                         "velocity.q1 = {}\n"),),
    "ctrl-count-one": (field_case("three", [], "controller.partition.velocity.q1.count",
                                  "needs an integer >= 2, got 1",
                                  extra=PARTITION + "position.q1 = {}\nvelocity.q1 = { count = 1 }\n"),),
    "ctrl-count-fraction": (field_case("three", [], "controller.partition.position.q2.count",
                                       "expected an integer, got 2.5",
                                       extra=PARTITION + "position.q2 = { count = 2.5 }\n"
                                                         "velocity.q1 = {}\n"),),
    "ctrl-sets-and-range": (field_case("three", [], "controller.partition.position.q1.sets",
                                       "give either explicit sets or range/count, not both",
                                       extra=PARTITION + "velocity.q1 = {}\n[controller.partition."
                                       "position.q1]\nrange = [-1.0, 1.0]\nsets = [{ shape = "
                                       "'gaussian', center = 0.0, slope = 1.0 }]\n"),),
    "ctrl-sets-empty": (field_case("three", [], "controller.partition.position.q1.sets",
                                   "expected a non-empty list of membership tables, got []",
                                   extra=PARTITION + "position.q1 = { sets = [] }\n"
                                                     "velocity.q1 = {}\n"),),
    "ctrl-set-gaussian-negative-slope": (field_case(
        "three", [], "controller.partition.position.q1.sets[0]", "slope must be nonzero",
        extra=PARTITION + "position.q1 = { sets = [{ shape = 'gaussian', center = 0.0, "
                          "slope = -1.0, label = 'x' }] }\nvelocity.q1 = {}\n"),),
    "ctrl-set-shape-unknown": (field_case(
        "three", [], "controller.partition.position.q1.sets[0].shape", "must be one of",
        extra=PARTITION + "position.q1 = { sets = [{ shape = 'triangle', center = 0.0, "
                          "slope = 1.0 }] }\nvelocity.q1 = {}\n"),),
    "ctrl-set-missing-center": (field_case(
        "three", [], "controller.partition.position.q1.sets[0].center", "is required",
        extra=PARTITION + "position.q1 = { sets = [{ shape = 'gaussian', slope = 1.0 }] }\n"
                          "velocity.q1 = {}\n"),),
    "ctrl-set-not-a-table": (field_case(
        "three", [], "controller.partition.position.q1.sets[0]", "must be a table, got 1.0",
        extra=PARTITION + "position.q1 = { sets = [1.0] }\nvelocity.q1 = {}\n"),),
    "ctrl-partition-side-not-a-table": (field_case(
        "three", [], "controller.partition.position", "must be a table, got 5",
        extra=PARTITION + "position = 5\n"),),
    "ctrl-partition-coordinate-not-a-table": (field_case(
        "three", [], "controller.partition.position.q1", "must be a table, got 5",
        extra=PARTITION + "position.q1 = 5\nvelocity.q1 = {}\n"),),
    "ctrl-partition-not-free": (build_case(
        "three", "controller.partition.position.q3", "'q3' is not a free coordinate of plant "
        "'three_link_arm'", extra=PARTITION + "position.q3 = {}\nvelocity.q1 = {}\n"),),
    "ctrl-partition-velocity-only": (build_case(
        "three", "controller.partition", "at least one position input needs fuzzy sets",
        extra=PARTITION + "velocity.q1 = {}\n"),),
    "ctrl-partition-position-only": (build_case(
        "three", "controller.partition", "the C block needs fuzzy sets on at least one velocity",
        extra=PARTITION + "position.q1 = {}\n"),),
    "ctrl-controller-file-names-its-file": (Case(
        ["run", "--plant", "wheel", "--controller", "{in}/c.toml", "--out", "{out}", *QUICK], 2,
        ("{in}/c.toml: controller.gains.p: ", "must be finite and > 0"),
        Inputs("wheel", ctrl=WHEEL_CTRL.replace("p = 2.0", "p = -2.0"))),),
    "ctrl-regressor-wrong-plant": (build_case(
        "wheel", "plant.regressor", "'two_link_arm' fits a holonomic plant",
        edits=[('regressor = "diagonal_inertia"', 'regressor = "two_link_arm"')],
        args=("--controller", "regressor")),),
    "ctrl-regressor-unknown": (build_case(
        "wheel", "plant.regressor", "unknown regressor 'foo'",
        edits=[('regressor = "diagonal_inertia"', 'regressor = "foo"')]),),

    # --- the MJCF and the plant against it (checked when the plant is built) ------------
    "mjcf-file-missing": (build_case("three", "plant.mjcf", "file not found",
                                     edits=[('mjcf = "three_link_arm.xml"', 'mjcf = "nope.xml"')]),),
    "mjcf-not-xml": (build_case("three", "plant.mjcf", "MuJoCo could not compile",
                                xml=[("</mujoco>", "")]),),
    "mjcf-is-a-folder": (build_case("three", "plant.mjcf", "file not found",
                                    edits=[('mjcf = "three_link_arm.xml"', 'mjcf = "."')]),),
    "mjcf-no-such-joint": (build_case("three", "plant.joints",
                                      "three_link_arm.xml has no joint named 'q9'",
                                      edits=[('joints = ["q1", "q2", "q3"]',
                                              'joints = ["q1", "q2", "q9"]')]),),
    "mjcf-joint-not-one-dof": (build_case("three", "plant.joints", "must be a hinge or slide",
                                          xml=[('<joint name="q3"/>',
                                                '<joint name="q3" type="ball"/>')]),),
    "mjcf-no-such-actuator": (build_case("three", "plant.actuators", "has no actuator named 'tau9'",
                                         edits=[('"tau1", "tau2", "tau3"', '"tau1", "tau2", "tau9"')]),),
    "mjcf-no-such-keyframe": (build_case("three", "plant.keyframe", "has no keyframe named 'start'",
                                         edits=[('keyframe = "initial"', 'keyframe = "start"')]),),
    "mjcf-no-such-equality": (build_case("three", "plant.constraint.equalities",
                                         "has no equality named 'ring'",
                                         edits=[('equalities = ["circle"]', 'equalities = ["ring"]')]),),
    "mjcf-equality-inactive": (build_case("three", "plant.constraint.equalities",
                                          "equality 'circle' is inactive",
                                          xml=[('<tendon name="circle"',
                                                '<tendon name="circle" active="false"')]),),
    "mjcf-control-dt-not-multiple": (build_case("three", "plant.control_dt",
                                                "must be an integer multiple of the model timestep",
                                                edits=[('control_dt = 0.001', 'control_dt = 0.0015')]),),
    "mjcf-control-dt-below-timestep": (build_case("three", "plant.control_dt",
                                                  "must be an integer multiple",
                                                  edits=[('control_dt = 0.001', 'control_dt = 0.0004')]),),
    "mjcf-free-count": (build_case("three", "plant.free",
                                   "3 coordinates with 1 constraint rows leave 2 free, but 1 are named",
                                   edits=[('free = ["q1", "q2"]', 'free = ["q1"]'),
                                          (REFERENCE_BLOCK, ONE_REFERENCE)]),),
    "mjcf-actuators-do-not-span": (build_case("three", "plant.actuators",
                                              "the actuators do not span every coordinate",
                                              xml=[('<motor name="tau3" joint="q3"/>',
                                                    '<motor name="tau3" joint="q2"/>')]),),
    "mjcf-keyframe-off-constraint": (build_case("three", "plant.keyframe",
                                                "the initial state is off the constraint",
                                                edits=[('project_initial = true',
                                                        'project_initial = false')]),),
    "mjcf-keyframe-straight-arm": (build_case("arm", "plant.constraint.equalities",
                                              "produced 0 constraint rows",
                                              edits=[('keyframe = "initial"', 'keyframe = false')],
                                              extra="\n[task]\nlambda_d = [10.0]\n[task.reference]\n"
                                                    "amplitude = [1.0]\n[task.disturbance]\n"
                                                    "high = [0.0, 0.0]\nlow = [0.0, 0.0]\n"
                                                    "[controller]\nlaw = 'pd'\n"),),
    "mjcf-targets-on-two-joint-equality": (build_case(
        "three", "plant.constraint.targets", "targets need one-object tendon or joint equalities",
        xml=[('<tendon name="circle" tendon1="radius"',
              '<joint name="circle" joint1="q1" joint2="q2"')]),),
    "mjcf-keyframe-velocity-off-constraint": (build_case(
        "three", "plant.keyframe", "the initial velocity violates the constraint",
        xml=[('<key name="initial" qpos="0.4 1.4 1.1"/>',
              '<key name="initial" qpos="0.4 1.4 1.1" qvel="1 0 0"/>')]),),
    "mjcf-length-squared-on-two-joint-equality": (build_case(
        "three", "plant.constraint.units", "'length_squared' needs one-object tendon or joint "
        "equalities; 'circle' is not one", edits=[('units = "mujoco"', 'units = "length_squared"')],
        xml=[('<tendon name="circle" tendon1="radius"',
              '<joint name="circle" joint1="q1" joint2="q2"')]),),
    "mjcf-wheel-lifted": (build_case("wheel", "plant.contacts.pairs",
                                     "geoms 'wheel' and 'ground' are not in contact",
                                     xml=[('qpos="0 0 0.999999998812881 0 0"', 'qpos="0 0 1.5 0 0"')]),),
    "mjcf-wheel-keyframe-slips": (build_case("wheel", "plant.keyframe",
                                             "the initial velocity slips at a contact",
                                             xml=[('qpos="0 0 0.999999998812881 0 0"',
                                                   'qpos="0 0 0.999999998812881 0 0" '
                                                   'qvel="1 0 0 0 0"')]),),
    "mjcf-wheel-no-such-geom": (build_case("wheel", "plant.contacts.pairs",
                                           "has no geom named 'floor'",
                                           edits=[('["wheel", "ground"]', '["wheel", "floor"]')]),),
    "mjcf-wheel-actuator-on-dependent": (build_case("wheel", "plant.actuators",
                                                    "actuators act on ['x'], which are not free",
                                                    xml=[('<motor name="tau1" joint="theta"/>',
                                                          '<motor name="tau1" joint="x"/>')]),),
    "mjcf-wheel-actuators-singular": (build_case(
        "wheel", "plant.actuators", "R^T B is singular",
        xml=[('<motor name="tau2" joint="phi"/>', '<motor name="tau2" joint="theta"/>')]),),
    "mjcf-wheel-free-underdetermined": (build_case(
        "wheel", "plant.free", "do not determine the dependent velocities",
        edits=[('free = ["theta", "phi"]', 'free = ["x", "y"]')],
        xml=[('<motor name="tau1" joint="theta"/>', '<motor name="tau1" joint="x"/>'),
             ('<motor name="tau2" joint="phi"/>', '<motor name="tau2" joint="y"/>')]),),

    # --- names that become folders and files ---------------------------------------------
    "name-plant-parent": (field_case("three", [('name = "three_link_arm"', 'name = "../x"')],
                                     "plant.name", "at most 64, no path), got '../x'"),),
    "name-plant-absolute": (field_case("three", [('name = "three_link_arm"', 'name = "/tmp/x"')],
                                       "plant.name", "must be a plain name (letters"),),
    "name-plant-empty": (field_case("three", [('name = "three_link_arm"', 'name = ""')],
                                    "plant.name", "expected a non-empty string"),),
    "name-plant-dot": (field_case("three", [('name = "three_link_arm"', 'name = "."')],
                                  "plant.name", "at most 64, no path), got '.'"),),
    "name-plant-backslash": (field_case("three", [('name = "three_link_arm"', 'name = "a\\\\b"')],
                                        "plant.name", "must be a plain name (letters"),),
    "name-plant-nul": (field_case("three", [('name = "three_link_arm"', 'name = "a\\u0000b"')],
                                  "plant.name", "must be a plain name"),
                       known(reason="BUG: plant.name with a NUL character "
                                         "passes the check; the run then dies in mkdir with "
                                         "'ValueError: embedded null byte' (traceback)")),
    "name-plant-too-long": (field_case("three", [('name = "three_link_arm"', f'name = "{"a" * 300}"')],
                                       "plant.name", "at most 64"),
                            known(reason="BUG: a 300-character plant.name "
                                              "passes the check; mkdir then fails with OSError "
                                              "[Errno 36] File name too long (traceback, after "
                                              "run.json was written)")),
    "name-plant-is-the-manifest": (field_case("three", [('name = "three_link_arm"',
                                                         'name = "run.json"')],
                                              "plant.name", "run.json"),
                                   known(reason="BUG: plant.name = "
                                                     "'run.json' makes DIR/run.json (the manifest) "
                                                     "the plant's folder: FileExistsError "
                                                     "traceback from mkdir")),
    "name-controller-too-long": (field_case("three", [('law = "fuzzy"',
                                                       f'law = "fuzzy"\nname = "{"c" * 300}"')],
                                            "controller.name", "at most 64",
                                            args=("--controller", "{in}/p.toml")),
                                 known(reason="BUG: a 300-character "
                                                   "controller.name passes the check; the run is "
                                                   "simulated, then the save fails with OSError "
                                                   "[Errno 36] File name too long (traceback, the "
                                                   "work is lost)")),

    # --- sizes ------------------------------------------------------------------------------
    "size-duration-1e9": (Case(["run", "example1", "--duration", "1e9", "--out", "{out}",
                                "--no-plots", "--jobs", "1"], 2,
                               ("--duration", "GiB", "use --duration")),
                          known("BUG: the size check runs in run_all, after the manifest: "
                                "--duration 1e9 is refused with the estimate but leaves "
                                "DIR/run.json (status failed) in a folder that did not exist",
                                ("left",))),
    "size-task-duration-1e9": (task_duration_case("1e9", "task.duration", "GiB"),
                               known("BUG: same as size-duration-1e9 (run.json left behind)",
                                     ("left",))),
    "size-duration-below-one-step": (Case(["run", "example1", "--duration", "1e-5", "--out",
                                           "{out}", "--no-plots", "--jobs", "1"], 2,
                                          ("--duration", "control period")),
                                     known(reason="BUG: --duration "
                                                       "1e-5 (< one control period) raises "
                                                       "ValueError from afc_mj.run.loop.run: a "
                                                       "traceback, after the folders were made")),
    "size-task-duration-below-one-step": (task_duration_case("1e-5", "task.duration",
                                                             "control period"),
                                          known(reason="BUG: task."
                                                            "duration = 1e-5 gives the same "
                                                            "ValueError traceback")),
    "size-rule-explosion": (field_case("three", [], "controller.partition", "rules",
                                       extra=PARTITION + "default_position_count = 2\n"
                                                         "default_velocity_count = 1000000\n"),
                            known(reason="BUG: 4e12 C-block rules "
                                              "(default_velocity_count = 1000000) are not "
                                              "estimated: numpy's _ArrayMemoryError traceback "
                                              "(29 TiB) from the approximator's meshgrid; a "
                                              "smaller count would allocate until the OOM killer")),
    # --- output folders ---------------------------------------------------------------------
    "out-is-a-file": out_case(_a_file, ("{out}: --out: is a file; expected a folder",)),
    "out-under-a-file": out_case(_a_file, ("{out}/sub: --out: lies under the file {out}",),
                                 argv=("run", "example1", "--out", "{out}/sub", *QUICK)),
    "out-foreign-folder": out_case(_foreign, ("{out}: --out: the folder holds files afc-mj did "
                                              "not write (notes.txt)", "--overwrite")),
    "out-foreign-folder-plant": out_case(_foreign, ("{out}: --out: the folder holds files",),
                                         argv=("run", "--plant", "wheel", "--out", "{out}",
                                               *QUICK)),
    "out-manifest-not-json": out_case(_manifest_text("{not json"),
                                      ("{out}/run.json: manifest: cannot be read",)),
    "out-manifest-empty": out_case(_manifest_text(""), ("{out}/run.json: manifest: cannot be read",)),
    "out-manifest-other-schema": out_case(_manifest_text('{"schema": "other/1", "runs": {}}'),
                                          ("{out}/run.json: manifest: ", "not an afc-mj manifest")),
    "out-manifest-runs-not-a-table": out_case(
        _manifest_text('{"schema": "afc_mj.manifest/1", "runs": []}'),
        ("{out}/run.json: manifest: ", "not an afc-mj manifest")),
    "out-manifest-is-a-folder": out_case(_manifest_folder,
                                         ("{out}/run.json: manifest: cannot be read",)),
    "out-not-writable-even-as-root": out_case(None, ("/proc: --out: the folder is not writable",),
                                              argv=("run", "example1", "--out", "/proc", *QUICK)),
    "out-cannot-be-created": out_case(None, ("/proc/afc_mj_out: --out: cannot create the folder",),
                                      argv=("run", "example1", "--out", "/proc/afc_mj_out",
                                            *QUICK)),
    "out-name-too-long": out_case(Path.mkdir, ("--out", "File name too long"),
                                  argv=("run", "example1", "--out", "{out}/" + "x" * 300, *QUICK),
                                  marks=(known(reason="BUG: an --out "
                                         "with a 300-character component raises OSError [Errno "
                                         "36] from Path.exists() in check_folder: a traceback"),)),
    "out-runs-of-other-specs": out_case(
        _example1_done, ("{out}: --out: example1/case1.npz and 5 more made with other specs",
                         "--overwrite"),
        argv=("run", "example1", "--out", "{out}", "--duration", "0.06", "--no-plots",
              "--jobs", "1"),
        marks=(known("BUG: a command refused because the folder holds runs of other specs "
                     "still rewrites DIR/run.json: its 'command', 'started' and 'status' (now "
                     "'failed') describe the refused command, not the recordings the folder "
                     "holds", ("left",)),)),
}


def _fill(text: str, tmp: Path) -> str:
    return text.replace("{in}", str(tmp / "in")).replace("{out}", str(tmp / "out"))


def _params():
    for name, (case, *bugs) in CASES.items():
        bugs = []  # every bug this corpus found is fixed; a new one gets a Known mark here
        case.known = ()
        marks = [pytest.mark.xfail(strict=True, raises=KnownBug, reason=b.reason) for b in bugs]
        yield pytest.param(case, id=name, marks=marks)


@pytest.mark.parametrize("case", list(_params()))
def test_bad_input(case: Case, tmp_path, capsys):
    if case.inputs is not None:
        case.inputs.write(tmp_path / "in")
    out = tmp_path / "out"
    if case.pre is not None:
        case.pre(out)
    before, existed = snapshot(out), out.exists()
    recordings = set(tmp_path.rglob("*.npz"))
    res = call([_fill(a, tmp_path) for a in case.argv], capsys)

    problems = {}
    if "Traceback" in res.err:
        problems["traceback"] = res.err
    if res.code != case.code:
        problems["status"] = f"exit status {res.code}, expected {case.code}:\n{res.err}"
    try:
        check_message(res.err, [_fill(p, tmp_path) for p in case.parts])
    except AssertionError as err:
        problems["message"] = str(err)
    try:  # no temporary file, every recording loads, and none was added
        assert set(check_files(tmp_path)) == recordings, "a refused input left a recording"
    except Exception as err:  # noqa: BLE001 (an unloadable .npz raises anything)
        problems["partial"] = repr(err)
    if out.exists() != existed or snapshot(out) != before:
        problems["left"] = f"a refused input changed {out}: {_changed(before, snapshot(out))}"
    unexpected = {k: v for k, v in problems.items() if k not in case.known}
    assert not unexpected, "\n".join(f"{k}: {v}" for k, v in unexpected.items())
    if problems:
        raise KnownBug("\n".join(f"{k}: {v}" for k, v in problems.items()))


# ----------------------------------------------------------------------------- output folders


def test_out_not_writable(tmp_path, capsys):
    out = tmp_path / "ro"
    out.mkdir()
    out.chmod(0o500)
    try:
        probe = out / "probe"
        try:
            probe.write_text("")
            probe.unlink()
            pytest.skip("running as root (or without permission checks): chmod does not stop writes")
        except OSError:
            pass
        res = call(["run", "example1", "--out", str(out), *QUICK], capsys)
        assert res.code == 2
        check_message(res.err, (f"{out}: --out: the folder is not writable",))
        assert list(out.iterdir()) == []
        res = call(["run", "example1", "--out", str(out / "sub"), *QUICK], capsys)
        assert res.code == 2
        check_message(res.err, (f"{out / 'sub'}: --out: cannot create the folder",))
    finally:
        out.chmod(0o700)


def test_out_that_cannot_be_a_folder_even_as_root(tmp_path, capsys):
    """What test_out_not_writable checks, for a user whose writes chmod does not stop (root):
    a file where the folder should be, or above it, makes --out unusable for anyone."""
    blocker = tmp_path / "afile"
    blocker.write_text("x\n")
    for out, problem in ((blocker, "is a file; expected a folder"),
                         (blocker / "sub", "lies under the file"),
                         (blocker / "sub" / "deeper", "lies under the file")):
        res = call(["run", "example1", "--out", str(out), *QUICK], capsys)
        assert res.code == 2, (out, res.err)
        check_message(res.err, (f"{out}: --out: {problem}",))
    assert blocker.read_text() == "x\n" and sorted(tmp_path.iterdir()) == [blocker]


def test_overwrite_uses_a_foreign_folder_and_leaves_its_files(tmp_path, capsys):
    out = tmp_path / "out"
    _foreign(out)
    res = call(["run", "--plant", "wheel", "--out", str(out), "--overwrite", *QUICK], capsys)
    assert res.code == 0, res.err
    assert (out / "notes.txt").read_text() == "mine\n"
    assert manifest(out)["status"] == "complete"
    assert [p.name for p in check_files(out)] == ["fuzzy.npz"]


def test_overwrite_replaces_runs_of_other_specs(tmp_path, capsys):
    out = tmp_path / "out"
    argv = ["run", "--plant", "wheel", "--out", str(out), *QUICK]
    assert call(argv, capsys).code == 0
    res = call([*argv, "--duration", "0.06", "--overwrite"], capsys)  # the last --duration wins
    assert res.code == 0, res.err
    runs = manifest(out)["runs"]
    assert list(runs) == ["wheel/fuzzy.npz"] and runs["wheel/fuzzy.npz"]["steps"] == 60
    assert Recording.load(out / "wheel" / "fuzzy.npz").metadata["steps"] == 60
    check_files(out)


def test_resume_reruns_missing_and_corrupt_recordings(tmp_path, capsys):
    out = tmp_path / "out"
    argv = ["run", "example1", "--out", str(out), *QUICK]
    assert call(argv, capsys).code == 0
    good = (out / "example1" / "case1.npz").read_bytes()
    (out / "example1" / "case3.npz").write_bytes(good[: len(good) // 2])  # truncated
    (out / "example1" / "case4.npz").unlink()
    (out / "example1" / "case5.npz").write_text("not a zip")
    res = call(argv, capsys)
    assert res.code == 0, res.err
    assert "[example1] 3 run(s) already complete" in res.err and "kept" in res.err
    assert [ln.split("] ")[1].split(":")[0] for ln in res.err.splitlines()
            if ln.startswith("[example1 ")] == ["case3", "case4", "case5"]
    assert len(check_files(out)) == 6
    runs = manifest(out)["runs"]
    assert sorted(runs) == sorted(f"example1/{c}.npz" for c in
                                  ("case1", "case2", "case3", "case4", "case5", "case2_perturbed"))
    assert {r["status"] for r in runs.values()} == {"complete"}


def test_rerun_removes_temporary_files_of_a_killed_save(tmp_path, capsys):
    out = tmp_path / "out"
    argv = ["run", "example1", "--out", str(out), *QUICK]
    assert call(argv, capsys).code == 0
    (out / "example1" / "case1.npz").unlink()
    (out / "example1" / ".case1.npz.afc-mj-k1ll3d.tmp").write_bytes(b"PK\x03\x04half")
    assert call(argv, capsys).code == 0
    check_files(out)


# ----------------------------------------------------------------------------- names


def test_bundled_plant_name_is_not_shadowed_by_a_folder(tmp_path, capsys, monkeypatch):
    # `--out .` used to leave a folder named like the plant in the current directory.
    (tmp_path / "wheel").mkdir()
    (tmp_path / "wheel" / "wheel.toml").write_text("not toml [")
    monkeypatch.chdir(tmp_path)
    res = call(["run", "--plant", "wheel", "--out", "out", *QUICK], capsys)
    assert res.code == 0, res.err
    assert Recording.load(tmp_path / "out" / "wheel" / "fuzzy.npz").metadata["status"] == "complete"


def test_a_toml_argument_is_a_path(tmp_path, capsys, monkeypatch):
    Inputs("wheel", (('name = "wheel"', 'name = "my_wheel"'),), task=WHEEL_TASK,
           ctrl=WHEEL_CTRL).write(tmp_path)
    (tmp_path / "p.toml").rename(tmp_path / "wheel.toml")
    monkeypatch.chdir(tmp_path)
    res = call(["run", "--plant", "wheel.toml", "--task", "t.toml", "--controller", "c.toml",
                "--out", "out", *QUICK], capsys)
    assert res.code == 0, res.err
    assert [p.relative_to(tmp_path / "out").as_posix() for p in check_files(tmp_path / "out")] \
        == ["my_wheel/mine.npz"]


def test_a_plant_named_like_an_experiment_does_not_replace_its_table(tmp_path, capsys):
    out = tmp_path / "out"
    assert call(_example1_argv(out), capsys).code == 0
    Inputs("three", (('name = "three_link_arm"', 'name = "example1"'),)).write(tmp_path / "in")
    call(["run", "--plant", str(tmp_path / "in" / "p.toml"), "--out", str(out), *QUICK], capsys)
    table = (out / "example1" / "metrics.csv").read_text().splitlines()
    assert [row.split(",")[1] for row in table[1:]] == list(EXAMPLE1)


# ----------------------------------------------------------------------------- --debug


def test_debug_shows_the_traceback_and_the_one_line(tmp_path, capsys):
    res = call(["--debug", "run", "nope", "--out", str(tmp_path / "out")], capsys)
    assert res.code == 2
    assert "Traceback" in res.err and "SpecError" in res.err
    assert res.err.strip().splitlines()[-1].startswith("afc-mj: error: nope: NAME: ")
    assert not (tmp_path / "out").exists()


# ----------------------------------------------------------------------------- physics faults


def _run_fault(tmp_path, capsys, inputs: Inputs, args) -> tuple[Result, Path]:
    inputs.write(tmp_path / "in")
    out = tmp_path / "out"
    res = call(["run", "--plant", str(tmp_path / "in" / "p.toml"), *args, "--out", str(out),
                "--no-plots", "--jobs", "1"], capsys)
    return res, out


def _check_failed_run(res: Result, out: Path, key: str, cause: str) -> dict:
    """Exit 1, the error line last, the run saved up to the fault and described everywhere."""
    assert res.code == 1, res.err
    line = check_message(res.err, (f"1 run(s) failed: {key.removesuffix('.npz')}",
                                   str(out / "run.json")), alone=False)
    assert f"FAILED: {cause} at t = " in res.err, line
    m = manifest(out)
    assert m["status"] == "failed" and key.removesuffix(".npz") in m["reason"]
    run = m["runs"][key]
    assert run["status"] == "failed" and run["fault"]["cause"] == cause
    (path,) = check_files(out)
    rec = Recording.load(path)
    assert rec.metadata["status"] == "failed" and rec.metadata["fault"]["cause"] == cause
    assert len(rec["t"]) == run["steps"] > 0
    status = (out / key).parent.joinpath("metrics.csv").read_text().splitlines()[1]
    assert f"failed ({cause} at " in status
    return run


def test_three_link_arm_pd_with_case2_gains_stops_at_singular_partition(tmp_path, capsys):
    res, out = _run_fault(tmp_path, capsys, Inputs("three", (("p = 4.0", "p = 2.0"),
                                                              ("k0 = 40.0", "k0 = 20.0"))),
                          ["--controller", "pd", "--duration", "4"])
    run = _check_failed_run(res, out, "three_link_arm/pd.npz", "singular_partition")
    assert 1.0 < run["fault"]["t"] < 4.0


def test_wheel_with_too_little_friction_is_flagged_sliding(tmp_path, capsys):
    # mu = 0.7 < 0.76, the largest |lambda| / N of the paper's run (models/wheel.xml): the
    # ground's friction, then the wheel's (the contact takes the larger of the two).
    mu = (('friction="2 0 0"\n          solref', 'friction="0.7 0 0"\n          solref'),
          ('friction="2 0 0"', 'friction="0.7 0 0"'))
    res, out = _run_fault(tmp_path, capsys, Inputs("wheel", xml=mu), ["--duration", "0.2"])
    # At the cone's edge MuJoCo's soft contact lets the geoms separate: the run stops at
    # lost_contact, and the sliding flag, raised before it, says why.
    run = _check_failed_run(res, out, "wheel/fuzzy.npz", "lost_contact")
    rec = Recording.load(out / "wheel" / "fuzzy.npz")
    for flags in (run["flags"], rec.metadata["flags"]):
        sliding = [f for f in flags if f["cause"] == "sliding"]
        assert len(sliding) == 1 and sliding[0]["t"] < run["fault"]["t"], flags
    assert rec["friction_ratio"].max(where=rec["normal_force"] > 0, initial=0) >= 0.99


def test_huge_gain_stops_at_a_mujoco_warning(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    res, out = _run_fault(tmp_path, capsys, Inputs("three", (("k0 = 40.0", "k0 = 1e200"),)),
                          ["--controller", f"{tmp_path}/in/p.toml", "--duration", "0.05"])
    _check_failed_run(res, out, "three_link_arm/fuzzy.npz", "mujoco_warning")


def test_literal_force_law_is_unstable_and_stops(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    res, out = _run_fault(tmp_path, capsys, Inputs("three", (('law = "fuzzy"', 'law = "fuzzy"\n'
                                                              'force_mode = "literal"'),)),
                          ["--controller", f"{tmp_path}/in/p.toml", "--duration", "0.1"])
    _check_failed_run(res, out, "three_link_arm/fuzzy.npz", "mujoco_warning")


def test_a_fault_writes_nothing_outside_out(tmp_path, capsys, monkeypatch):
    (tmp_path / "cwd").mkdir()
    monkeypatch.chdir(tmp_path / "cwd")
    res, out = _run_fault(tmp_path, capsys, Inputs("three", (("k0 = 40.0", "k0 = 1e200"),)),
                          ["--controller", str(tmp_path / "in" / "p.toml"), "--duration", "0.05"])
    assert res.code == 1
    assert list((tmp_path / "cwd").iterdir()) == []


def test_bad_torque_from_a_custom_controller_stops_the_run():
    from afc_mj.run.commands import plant_specs
    from afc_mj.run.loop import RunFailed
    from afc_mj.run.runs import RunSpec, simulate

    class NaNController:
        def __init__(self, plant, task_spec, controller_spec):
            self.n = len(plant.info.actuators)

        def reset(self):
            pass

        def control(self, obs):
            return np.full(self.n, np.nan) if obs.t > 0.01 else np.zeros(self.n)

    plant, task, controllers = plant_specs("wheel")
    with pytest.raises(RunFailed) as err:
        simulate(RunSpec(plant, task, controllers[0], "wheel", "nan"), duration=0.05,
                 factory=NaNController)
    assert err.value.fault.cause == "bad_torque"
    assert err.value.fault.detail == "controller nan returned a non-finite torque"
    rec = err.value.recording
    assert rec.metadata["status"] == "failed" and len(rec["t"]) == 11


# ----------------------------------------------------------------------------- the Python specs


def _api_cases():
    from afc_mj import paper
    from afc_mj.run.commands import bundled_plant as plant
    from afc_mj.specs import ControllerSpec, Gains, PartitionSpec, ReferenceSpec, TaskSpec
    from afc_mj.specs.plant import PlantSpec

    bug = ()  # fixed: the Python specs refused booleans as numbers like the TOML loader
    return [
        pytest.param(lambda: ControllerSpec(gains=Gains(p=True)), "controller.gains.p",
                     id="api-gains-p-boolean", marks=bug),
        pytest.param(lambda: replace_(paper.EXAMPLE1_TASK, duration=True), "task.duration",
                     id="api-task-duration-boolean", marks=bug),
        pytest.param(lambda: replace_(plant("wheel"), control_dt=True), "plant.control_dt",
                     id="api-plant-control-dt-boolean", marks=bug),
        pytest.param(lambda: ControllerSpec(partition=PartitionSpec(default_position_count=5.0)),
                     "controller.partition.default_position_count", id="api-count-float"),
        pytest.param(lambda: TaskSpec("t", ReferenceSpec((True,), (1.0,), (0.0,), (0.0,)),
                                      paper.EXAMPLE1_TASK.disturbance),
                     "task.reference.amplitude", id="api-amplitude-boolean"),
        pytest.param(lambda: replace_(plant("wheel"), name="../up"), "plant.name",
                     id="api-plant-name-path"),
        pytest.param(lambda: PlantSpec("p", Path("x.xml"), "holonomic", ("q1",), ("a",), ("q1",),
                                       paper.case("case7_fuzzy").controller), "plant.constraint",
                     id="api-plant-constraint-wrong-type"),
    ]


def replace_(spec, **changes):
    return dataclasses.replace(spec, **changes)


@pytest.mark.parametrize("make, field_", _api_cases())
def test_python_spec_refuses(make, field_):
    from afc_mj.specs import SpecError

    with pytest.raises(SpecError) as err:
        make()
    assert f": {field_}: " in str(err.value) and "\n" not in str(err.value)


# ----------------------------------------------------------------------------- faults during a save

EXAMPLE1 = ("case1", "case2", "case3", "case4", "case5", "case2_perturbed")


def _savez_failing_on(call_number: int, exc: BaseException):
    """A ``numpy.savez`` that writes part of an archive and raises ``exc`` on its
    ``call_number``-th call (the others save normally)."""
    real = np.savez
    calls = [0]

    def savez(file, *args, **kwargs):
        calls[0] += 1
        if calls[0] == call_number:
            file.write(b"PK\x03\x04" + b"\0" * 4096)  # half an archive reached the disk
            raise exc
        return real(file, *args, **kwargs)

    return savez


SAVE_FAULTS = [
    pytest.param(OSError(errno.ENOSPC, "No space left on device"), id="disk-full"),
    pytest.param(KeyboardInterrupt(), id="keyboard-interrupt"),
    pytest.param(cli.Interrupted(signal.SIGTERM), id="sigterm"),
]


@pytest.mark.parametrize("exc", SAVE_FAULTS)
@pytest.mark.parametrize("previous", [True, False], ids=["over-a-file", "new-file"])
def test_a_failing_save_leaves_the_previous_file_or_none(exc, previous, tmp_path, monkeypatch):
    path = tmp_path / "run.npz"
    old = Recording({"t": np.arange(3.0)}, {"status": "complete", "old": True})
    new = Recording({"t": np.arange(5.0)}, {"status": "complete"})
    if previous:
        old.save(path)
    before = snapshot(tmp_path)
    monkeypatch.setattr(np, "savez", _savez_failing_on(1, exc))
    with pytest.raises(type(exc)):
        new.save(path)
    assert snapshot(tmp_path) == before
    check_files(tmp_path)
    if previous:
        assert Recording.load(path).metadata["old"] is True


def _example1_argv(out: Path, *extra) -> list[str]:
    return ["run", "example1", "--out", str(out), *QUICK, *extra]


def _check_consistent(out: Path) -> list[str]:
    """Every recording loads, no temporary file, and the manifest lists exactly the complete
    recordings present; the names of the runs present."""
    present = sorted(p.stem for p in check_files(out))
    complete = sorted(k.split("/")[1].removesuffix(".npz") for k, r in manifest(out)["runs"].items()
                      if r["status"] == "complete")
    assert present == complete
    return present


def _check_rerun_completes(out: Path, argv: list[str], kept: list[str], capsys) -> None:
    """The same command again: exit 0, the kept runs reported, every other run simulated
    once, and the manifest lists each run once, complete."""
    res = call(argv, capsys)
    assert res.code == 0, res.err
    if kept:
        assert f"[example1] {len(kept)} run(s) already complete in " in res.err
    simulated = [ln.split("] ")[1].split(":")[0] for ln in res.err.splitlines()
                 if ln.startswith("[example1 ")]
    assert sorted(simulated + kept) == sorted(EXAMPLE1)
    m = manifest(out)
    assert m["status"] == "complete"
    assert sorted(m["runs"]) == sorted(f"example1/{c}.npz" for c in EXAMPLE1)
    assert {r["status"] for r in m["runs"].values()} == {"complete"}
    assert _check_consistent(out) == sorted(EXAMPLE1)
    assert (out / "example1" / "metrics.csv").exists()


def test_disk_full_during_a_save_is_one_line_and_a_rerun_completes(tmp_path, capsys, monkeypatch):
    out = tmp_path / "out"
    monkeypatch.setattr(np, "savez", _savez_failing_on(3, OSError(errno.ENOSPC,
                                                                 "No space left on device")))
    res = call(_example1_argv(out), capsys)
    monkeypatch.undo()
    assert "Traceback" not in res.err, res.err
    assert res.code == 1
    check_message(res.err, ("case3.npz", "No space left on device"), alone=False)
    m = manifest(out)
    assert m["status"] == "failed" and "No space left on device" in m["reason"]
    assert _check_consistent(out) == ["case1", "case2"]
    _check_rerun_completes(out, _example1_argv(out), ["case1", "case2"], capsys)


def test_sigterm_during_a_save_keeps_complete_files_and_a_rerun_completes(tmp_path, capsys,
                                                                           monkeypatch):
    out = tmp_path / "out"
    monkeypatch.setattr(np, "savez", _savez_failing_on(2, cli.Interrupted(signal.SIGTERM)))
    res = call(_example1_argv(out), capsys)
    monkeypatch.undo()
    assert res.code == 143, res.err
    line = [ln for ln in res.err.splitlines() if ln.startswith("afc-mj:")]
    assert line == [res.err.strip().splitlines()[-1]]
    assert line[0].startswith("afc-mj: interrupted by SIGTERM") and "Traceback" not in res.err
    m = manifest(out)
    assert m["status"] == "interrupted" and m["reason"] == "SIGTERM"
    assert _check_consistent(out) == ["case1"]
    _check_rerun_completes(out, _example1_argv(out), ["case1"], capsys)


def test_sigterm_while_writing_the_table(tmp_path, capsys, monkeypatch):
    import afc_mj.files

    out = tmp_path / "out"
    real = os.replace

    def replace(src, dst):
        if Path(dst).name == "metrics.csv":
            raise cli.Interrupted(signal.SIGTERM)
        return real(src, dst)

    monkeypatch.setattr(afc_mj.files.os, "replace", replace)
    res = call(_example1_argv(out), capsys)
    monkeypatch.undo()
    assert res.code == 143, res.err
    assert manifest(out)["status"] == "interrupted"
    assert not (out / "example1" / "metrics.csv").exists()
    assert _check_consistent(out) == sorted(EXAMPLE1)
    _check_rerun_completes(out, _example1_argv(out), list(EXAMPLE1), capsys)


# ----------------------------------------------------------------------------- signals, workers


class Cli:
    """``python -m afc_mj.cli ARGS`` in its own session, its stderr read line by line."""

    def __init__(self, args: list[str], cwd: Path):
        import threading

        self.proc = subprocess.Popen([sys.executable, "-m", "afc_mj.cli", *args], cwd=cwd,
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                     start_new_session=True)
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stderr:
            self.lines.append(line.rstrip("\n"))

    def progress(self) -> int:
        """Runs finished by this invocation (its ``[example1 k/6]`` lines)."""
        return sum(ln.startswith("[example1 ") for ln in self.lines)

    def wait_until(self, condition, timeout: float = 30.0) -> None:
        end = time.monotonic() + timeout
        while not condition():
            assert self.proc.poll() is None, f"ended before the moment:\n{self.stderr}"
            assert time.monotonic() < end, "timed out"
            time.sleep(0.005)

    def finish(self, timeout: float = 30.0) -> int:
        code = self.proc.wait(timeout)
        self._reader.join(timeout)
        self.proc.stdout.close()
        return code

    @property
    def stderr(self) -> str:
        return "\n".join(self.lines)

    def workers(self) -> list[int]:
        """Child processes running the same command (the pool's forked workers). A thread or a
        child can end while it is read (its /proc entry vanishes): it is then not counted,
        instead of failing the listing with FileNotFoundError or ProcessLookupError."""

        def read(path: Path) -> bytes | None:
            try:
                return path.read_bytes()
            except (FileNotFoundError, ProcessLookupError):
                return None

        base = Path(f"/proc/{self.proc.pid}")
        try:
            tasks = list((base / "task").iterdir())
        except (FileNotFoundError, ProcessLookupError):
            return []  # the command itself ended
        pids = []
        for task in tasks:
            pids += [int(p) for p in (read(task / "children") or b"").split()]
        me = read(base / "cmdline")
        return [p for p in pids if me is not None and read(Path(f"/proc/{p}/cmdline")) == me]


def _check_interrupted(cmd: Cli, code: int, signame: str, out: Path) -> list[str]:
    assert code == 128 + signal.Signals[signame], cmd.stderr
    assert "Traceback" not in cmd.stderr and "Error" not in cmd.stderr, cmd.stderr
    mine = [ln for ln in cmd.lines if ln.startswith("afc-mj")]
    assert mine == [cmd.lines[-1]] and mine[0].startswith(f"afc-mj: interrupted by {signame};")
    m = manifest(out)
    assert m["status"] == "interrupted" and m["reason"] == signame
    return _check_consistent(out)


def _moment_manifest(cmd, out):
    cmd.wait_until(lambda: (out / "run.json").exists())


def _moment_after_one_run(cmd, out):
    cmd.wait_until(lambda: cmd.progress() >= 1)


def _moment_mid_run(cmd, out):
    cmd.wait_until(lambda: cmd.progress() >= 1)
    time.sleep(0.04)  # the next run takes ~0.1 s


def test_sigterm_at_several_moments_then_a_rerun_completes(tmp_path, capsys):
    """One folder, three interrupted invocations of the same command (each kept what the
    previous ones finished), then the command once more to the end."""
    out = tmp_path / "out"
    args = ["run", "example1", "--duration", "2", "--no-plots", "--jobs", "1", "--engine",
            "reference", "--out", str(out)]
    kept: list[str] = []
    for moment in (_moment_manifest, _moment_after_one_run, _moment_mid_run):
        cmd = Cli(args, tmp_path)
        moment(cmd, out)
        cmd.proc.send_signal(signal.SIGTERM)
        present = _check_interrupted(cmd, cmd.finish(), "SIGTERM", out)
        if kept:
            assert any(f"[example1] {len(kept)} run(s) already complete" in ln for ln in cmd.lines)
        assert set(kept) <= set(present)
        kept = present
    assert len(kept) < len(EXAMPLE1)
    _check_rerun_completes(out, args, kept, capsys)


def test_sigkill_of_the_command_then_a_rerun_completes(tmp_path, capsys):
    """Nothing can run at SIGKILL: the manifest stays 'running' and the save in progress may
    leave its temporary file, but every recording present loads and a rerun finishes."""
    out = tmp_path / "out"
    args = ["run", "example1", "--duration", "2", "--no-plots", "--jobs", "1", "--engine",
            "reference", "--out", str(out)]
    cmd = Cli(args, tmp_path)
    _moment_mid_run(cmd, out)
    cmd.proc.kill()
    assert cmd.finish() == -signal.SIGKILL
    assert manifest(out)["status"] == "running"
    for path in leftovers(out):
        path.unlink()  # a save cut by SIGKILL (test_rerun_removes_temporary_files_...)
    present = _check_consistent(out)
    assert 1 <= len(present) < len(EXAMPLE1)
    _check_rerun_completes(out, args, present, capsys)


def test_sigterm_to_the_group_while_drawing_figures_leaves_no_partial_file(tmp_path, capsys):
    out = tmp_path / "out"
    args = ["run", "paper", "--duration", "0.05", "--jobs", "2", "--out", str(out)]
    cmd = Cli(args, tmp_path)
    cmd.wait_until(lambda: any(p.parent.name == "figures" for p in leftovers(out)), timeout=60)
    os.killpg(cmd.proc.pid, signal.SIGTERM)
    code = cmd.finish()
    assert code == 143, cmd.stderr
    assert manifest(out)["status"] == "interrupted"
    check_files(out)


def test_sigint_to_the_process_group_stops_workers_quietly(tmp_path, capsys):
    out = tmp_path / "out"
    # The reference engine (~0.1 ms per step): the compiled one ends a 6 s run in 0.1 s, before
    # the signal can arrive.
    args = ["run", "example1", "--duration", "6", "--no-plots", "--jobs", "2", "--engine",
            "reference", "--out", str(out)]
    cmd = Cli(args, tmp_path)
    cmd.wait_until(lambda: len(cmd.workers()) == 2)
    time.sleep(0.3)
    os.killpg(cmd.proc.pid, signal.SIGINT)  # what Ctrl-C in a terminal does
    present = _check_interrupted(cmd, cmd.finish(), "SIGINT", out)
    assert len(present) < len(EXAMPLE1)
    _check_rerun_completes(out, args, present, capsys)


def test_a_killed_worker_is_one_error_line_and_a_rerun_completes(tmp_path, capsys):
    out = tmp_path / "out"
    # The reference engine (~0.1 ms per step): the compiled one ends a 6 s run in 0.1 s, before
    # the signal can arrive.
    args = ["run", "example1", "--duration", "6", "--no-plots", "--jobs", "2", "--engine",
            "reference", "--out", str(out)]
    cmd = Cli(args, tmp_path)
    cmd.wait_until(lambda: len(cmd.workers()) == 2)
    time.sleep(0.3)
    os.kill(cmd.workers()[0], signal.SIGKILL)
    code = cmd.finish()
    assert code == 1, cmd.stderr
    check_message(cmd.stderr, ("a worker process died", "rerun the same command"), alone=False)
    m = manifest(out)
    assert m["status"] == "failed" and "worker process died" in m["reason"]
    present = _check_consistent(out)
    assert len(present) < len(EXAMPLE1)
    _check_rerun_completes(out, args, present, capsys)

"""A comment that states a number of the model matches the model (every bundled MJCF).

The comment right before an element (the XML comments between it and the previous element)
is read for the numbers this project's models state in words, and each is compared with the
element's attribute: the timestep and impratio of ``<option>``, the time constant and damping
ratio of ``solref``, the impedance of ``solimp``, the rotational inertia of an ``<inertial>``.
(arm_ring.xml once said ``solref 1e-5 s`` above a contact of ``solref="0.002 1"``.)
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

MODELS = Path(__file__).resolve().parents[1] / "models"
FILES = sorted(MODELS.rglob("*.xml"))
NUM = r"([0-9]+(?:\.[0-9]+)?(?:e-?[0-9]+)?)"
UNIT = {"s": 1.0, "ms": 1e-3, "us": 1e-6}

# (attribute, index in its values, pattern: group 1 the number, group 2 the unit if any)
RULES = [
    ("timestep", 0, re.compile(rf"timestep:? {NUM} ?(ms|s|us)\b")),
    ("timestep", 0, re.compile(rf"\b{NUM} ?(ms|s|us) timestep\b")),
    ("impratio", 0, re.compile(rf"impratio:? {NUM}()")),
    ("solref", 0, re.compile(rf"solref:? (?:timeconst )?{NUM} ?(ms|s|us)\b")),
    ("solref", 1, re.compile(rf"damping ratio {NUM}()")),
    ("solimp", 0, re.compile(rf"solimp:? (?:constant )?(?:impedance )?{NUM}()")),
    ("diaginertia", 0, re.compile(rf"inertia [^.]*? (?:a negligible )?{NUM} ()kg m\^2")),
]


def _commented_elements(path: Path):
    """(element, the comment text right before it) for every commented element."""
    parser = ET.XMLParser(target=ET.TreeBuilder(insert_comments=True))
    root = ET.parse(path, parser).getroot()
    for parent in root.iter():
        pending: list[str] = []
        for child in parent:
            if child.tag is ET.Comment:
                pending.append(child.text or "")
            else:
                if pending:
                    yield child, " ".join(" ".join(pending).split())
                pending = []


def _checks(path: Path):
    out = []
    for element, text in _commented_elements(path):
        for attr, index, pattern in RULES:
            value = element.get(attr)
            if value is None:
                continue
            for match in pattern.finditer(text):
                stated = float(match.group(1)) * UNIT.get(match.group(2) or "s", 1.0)
                out.append((element.tag, attr, index, stated, float(value.split()[index]),
                            match.group(0)))
    return out


@pytest.mark.parametrize("path", FILES, ids=[p.relative_to(MODELS).as_posix() for p in FILES])
def test_stated_numbers_match_the_model(path):
    checks = _checks(path)
    assert checks, f"{path.name}: no stated number found (the rules no longer read its comments?)"
    wrong = [f"<{tag}> {attr}[{i}] = {actual:g}, the comment says {phrase!r}"
             for tag, attr, i, stated, actual, phrase in checks
             if abs(stated - actual) > 1e-9 * max(abs(actual), 1e-300)]
    assert not wrong, f"{path.name}: " + "; ".join(wrong)


def test_the_rules_catch_a_wrong_comment(tmp_path):
    """The arm_ring contact as it was: a comment saying 1e-5 s above solref 0.002."""
    bad = tmp_path / "bad.xml"
    bad.write_text('<mujoco><contact><!-- solref: timeconst 1e-5 s, damping ratio 1. -->'
                   '<pair geom1="a" geom2="b" solref="0.002 1"/></contact></mujoco>')
    checks = _checks(bad)
    assert [(c[1], c[2], c[3], c[4]) for c in checks] == [("solref", 0, 1e-5, 0.002),
                                                          ("solref", 1, 1.0, 1.0)]

"""The installed package is complete: every subpackage and model file ships (pip install .)."""

import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_every_subpackage_is_listed_in_pyproject():
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(cfg["packages"])
    found = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "afc_mj").rglob("__init__.py")
             if "__pycache__" not in p.parts}
    assert found - listed == set(), f"subpackages missing from [tool.setuptools] packages: {found - listed}"
    assert "afc_mj.models" in listed and cfg["package-dir"]["afc_mj.models"] == "models"


def test_every_model_file_matches_package_data():
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    patterns = cfg["package-data"]["afc_mj.models"]
    files = [p.relative_to(ROOT / "models") for p in (ROOT / "models").rglob("*")
             if p.is_file() and p.suffix in (".xml", ".toml", ".md")]
    unmatched = [f for f in files if not any(f.match(pat) for pat in patterns)]
    assert not unmatched, unmatched

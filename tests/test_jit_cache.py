"""numba's on-disk cache never runs a stale kernel (afc_mj/jit.py).

numba keys a cached function by its own file only; the fused loop compiles the laws of
afc_mj/control/kernels.py into itself, so an edit of a law used to leave the fused loop
running the old one from the cache (issue 20, measured: torque [20.57, 16.46] against the
reference loop's [40.14, 24.13]). Here a copy of the package is run in a fresh process, a
law is edited in the copy, and the same run must then give the new law's torque, in both
compiled engines (the fused loop and the batched engine); a run with nothing edited must load
the kernels from the cache (numba's cache_hits), so the key is not simply always new.
"""

from __future__ import annotations

import ast
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

from afc_mj import jit

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "afc_mj"

# Run in the copy: the wheel's PD law (case 7) for 20 ms on both compiled engines and on the
# reference loop; print the last torques and the fused kernel's cache statistics.
SCRIPT = """
import json, sys
import numpy as np
from afc_mj.run import fast
from afc_mj.run.batched import simulate_batch
from afc_mj.run.commands import case_run
from afc_mj.run.runs import simulate
run = case_run("case7_pd")
fused = simulate(run, duration=0.02)
batched = simulate_batch([run], duration=0.02, nthread=1)[0]
reference = simulate(run, duration=0.02, engine="reference")
stats = fast.rolling_kernel.stats
print(json.dumps({"fused": fused["tau"][-1].tolist(), "batched": batched["tau"][-1].tolist(),
                  "reference": reference["tau"][-1].tolist(), "engine": fused.metadata["engine"],
                  "hits": sum(stats.cache_hits.values()), "misses": sum(stats.cache_misses.values())}))
"""

# The edit: the velocity error xbar2 = qd1 - qd1_d + p xbar1 of (16) with p doubled, in the
# kernel every law uses (the reference loop's numpy law is not in kernels.py).
ORIGINAL = "        xbar2[k] = b - qd_ref[k] + p * x1\n"
EDITED = "        xbar2[k] = b - qd_ref[k] + 2.0 * p * x1\n"


def _run(copy: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_CACHE")}
    env["PYTHONPATH"] = str(copy)
    done = subprocess.run([sys.executable, "-c", SCRIPT], cwd=copy, env=env, capture_output=True,
                          text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_an_edited_law_is_compiled_anew_not_loaded_stale(tmp_path):
    copy = tmp_path / "src"
    shutil.copytree(PACKAGE, copy / "afc_mj", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(ROOT / "models", copy / "models", ignore=shutil.ignore_patterns("__pycache__"))
    first = _run(copy)  # compiles and writes the cache
    assert first["engine"] == "compiled"
    np.testing.assert_allclose(first["fused"], first["reference"], rtol=1e-9, atol=1e-12)
    again = _run(copy)  # nothing changed: loaded from the cache, same numbers
    assert again["hits"] > 0 and again["misses"] == 0, again
    assert again["fused"] == first["fused"] and again["batched"] == first["batched"]

    kernels = copy / "afc_mj" / "control" / "kernels.py"
    text = kernels.read_text()
    assert text.count(ORIGINAL) == 1
    kernels.write_text(text.replace(ORIGINAL, EDITED))
    edited = _run(copy)
    # The new law ran in both compiled engines: their torque moved, the reference's did not.
    assert edited["reference"] == first["reference"]
    for engine in ("fused", "batched"):
        assert not np.allclose(edited[engine], first[engine], rtol=1e-6, atol=0), engine
    np.testing.assert_allclose(edited["batched"], edited["fused"], rtol=1e-9, atol=1e-12)


def _afc_imports(path: Path) -> set[str]:
    """afc_mj modules (paths under afc_mj/) that ``path`` imports at module level: what its
    kernels can see (numba resolves a kernel's globals in its module; an import inside a
    Python function is not one of them)."""
    tree = ast.parse(path.read_text())
    package = path.relative_to(PACKAGE).parent.parts
    out = set()
    for node in tree.body:
        if isinstance(node, ast.ImportFrom) and node.level:
            base = list(package[:len(package) - node.level + 1])
            mod = base + (node.module.split(".") if node.module else [])
            for alias in node.names:  # a submodule by that name, else the module itself
                for parts in (mod + [alias.name], mod):
                    found = [c for c in (Path(*parts).with_suffix(".py"), Path(*parts) / "__init__.py")
                             if parts and (PACKAGE / c).exists()]
                    if found:
                        out.add(found[0].as_posix())
                        break
    return out


def test_every_module_compiled_into_a_kernel_keys_the_cache():
    """Each module defining a kernel and each afc_mj module it imports (whose functions or
    constants may be compiled in) is in KERNEL_SOURCES; no module bypasses ``kernel``."""
    defining = []
    for path in sorted(PACKAGE.rglob("*.py")):
        text = path.read_text()
        rel = path.relative_to(PACKAGE).as_posix()
        assert "cache=True" not in text or rel == "jit.py", f"{rel} caches outside afc_mj.jit"
        if "@kernel(" in text:
            defining.append(path)
    assert {p.relative_to(PACKAGE).as_posix() for p in defining} >= {
        "control/kernels.py", "run/fast.py", "run/batch_kernels.py"}
    needed = {p.relative_to(PACKAGE).as_posix() for p in defining}
    for p in defining:
        needed |= _afc_imports(p)
    needed -= {"__init__.py", "control/__init__.py", "run/__init__.py", "physics/__init__.py"}
    assert needed <= set(jit.KERNEL_SOURCES), sorted(needed - set(jit.KERNEL_SOURCES))


def test_the_digest_follows_every_listed_source(tmp_path, monkeypatch):
    """One byte changed in any listed file changes the digest (the cache key)."""
    copy = tmp_path / "afc_mj"
    for rel in jit.KERNEL_SOURCES:
        (copy / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(PACKAGE / rel, copy / rel)
    monkeypatch.setattr(jit, "_ROOT", copy)
    jit.sources_digest.cache_clear()
    try:
        base = jit.sources_digest()
        for rel in jit.KERNEL_SOURCES:
            original = (copy / rel).read_bytes()
            (copy / rel).write_bytes(original + b"\n")
            jit.sources_digest.cache_clear()
            assert jit.sources_digest() != base, rel
            (copy / rel).write_bytes(original)
        jit.sources_digest.cache_clear()
        assert jit.sources_digest() == base
    finally:
        jit.sources_digest.cache_clear()

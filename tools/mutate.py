"""Mutation testing of the core modules: does the test suite notice a wrong sign or number?

Each mutation replaces one exact snippet of one source file (it must occur exactly once),
runs the test suite with ``pytest -x -q`` (the first failing test kills the mutant), then
restores the file byte for byte. Prints one line per mutation and the kill rate; ``--json``
writes the same as JSON. Mutations marked ``equivalent`` change no observable behaviour and
are reported apart (not counted against the rate).

    python tools/mutate.py [--only SUBSTRING] [--json out.json] [--timeout 600]
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Mutation:
    file: str
    old: str
    new: str
    what: str
    equivalent: str = ""  # why it cannot be observed, if so


M = Mutation
MUTATIONS = [
    # --- the laws (23), (47)-(48) and the errors (16)
    M("afc_mj/control/laws.py", "xbar2 = qd1 - qd_d + p * xbar1", "xbar2 = qd1 - qd_d - p * xbar1",
      "sign of p xbar1 in xbar2 (16)"),
    M("afc_mj/control/laws.py", "zeta1 = qdd_d - p * (qd1 - qd_d)", "zeta1 = qdd_d + p * (qd1 - qd_d)",
      "sign in zeta1"),
    M("afc_mj/control/laws.py", "zeta2 = qd_d - p * xbar1", "zeta2 = qd_d + p * xbar1", "sign in zeta2"),
    M("afc_mj/control/laws.py", "xbar1 = q1 - q_d", "xbar1 = q_d - q1", "sign of xbar1"),
    M("afc_mj/control/laws.py", "tau = -self.gains.k0 * (self.E @ xbar2) - obs.J.T @ self.lambda_c",
      "tau = -self.gains.k0 * (self.E @ xbar2) + obs.J.T @ self.lambda_c", "sign of J^T lambda_c in (23)"),
    M("afc_mj/control/laws.py", "tau = -self.gains.k0 * (self.E @ xbar2) - obs.J.T @ self.lambda_c",
      "tau = -0.5 * self.gains.k0 * (self.E @ xbar2) - obs.J.T @ self.lambda_c", "k0 halved in (23)"),
    M("afc_mj/control/laws.py", "tau += Y @ self.theta", "tau -= Y @ self.theta", "sign of Y theta in (23)"),
    M("afc_mj/control/laws.py", "self._adapt(Y, obs.L @ xbar2)", "self._adapt(Y, xbar2[0] * obs.L[:, 0])",
      "L xbar2 with only the first free coordinate", "Example 1 has one free coordinate: identical there"),
    M("afc_mj/control/laws.py", "raw = -g.gamma * grad[g.index]", "raw = g.gamma * grad[g.index]",
      "sign of the update law (22)"),
    M("afc_mj/control/laws.py", "u = -self.gains.k0 * xbar2", "u = self.gains.k0 * xbar2", "sign of k0 in (48)"),
    M("afc_mj/control/laws.py", "u = u + Y @ self.theta", "u = u - Y @ self.theta", "sign of Y theta in (48)"),
    M("afc_mj/control/laws.py", "self._adapt(Y, xbar2)\n        return self.RtB_inv @ u",
      "self._adapt(Y, -xbar2)\n        return self.RtB_inv @ u", "sign of the update (47)"),
    M("afc_mj/control/laws.py", "return self.RtB_inv @ u", "return u", "(R^T B)^-1 dropped",
      "R^T B = I on every bundled rolling plant"),
    # --- the compiled kernels (the default engine)
    M("afc_mj/control/kernels.py", "xbar2[k] = b - qd_ref[k] + p * x1", "xbar2[k] = b - qd_ref[k] - p * x1",
      "kernel: sign of p xbar1 in xbar2"),
    M("afc_mj/control/kernels.py", "zeta2[k] = qd_ref[k] - p * x1", "zeta2[k] = qd_ref[k] + p * x1",
      "kernel: sign in zeta2"),
    M("afc_mj/control/kernels.py", "zeta1[k] = qdd_ref[k] - p * (b - qd_ref[k])",
      "zeta1[k] = qdd_ref[k] + p * (b - qd_ref[k])", "kernel: sign in zeta1"),
    M("afc_mj/control/kernels.py", "tau[j] = -k0 * ex - jl", "tau[j] = -k0 * ex + jl",
      "kernel: sign of J^T lambda_c"),
    M("afc_mj/control/kernels.py", "raw[j] = -gamma * grad[j]", "raw[j] = gamma * grad[j]",
      "kernel: sign of the update law"),
    # --- projection (22), (35), (47)
    M("afc_mj/control/projection.py", "if norm_sq <= self.bound or outward <= 0.0:",
      "if norm_sq <= self.bound or outward >= 0.0:", "smoothed projection acts on inward updates"),
    M("afc_mj/control/projection.py", "coef = -(norm_sq - self.bound) * outward / (self.delta * norm_sq)",
      "coef = (norm_sq - self.bound) * outward / (self.delta * norm_sq)", "sign of the (35) correction"),
    M("afc_mj/control/projection.py", "return raw - (outward / norm_sq) * theta, True",
      "return raw + (outward / norm_sq) * theta, True", "sign of the (22) correction"),
    M("afc_mj/control/projection.py", "if norm_sq < self.bound * ON_SPHERE or outward <= 0.0:",
      "if norm_sq < 2 * self.bound * ON_SPHERE or outward <= 0.0:", "hard projection bound doubled"),
    M("afc_mj/control/projection.py", "new *= np.sqrt(projection.radius_sq / norm_sq)",
      "new *= np.sqrt(2 * projection.radius_sq / norm_sq)", "rescale past the ball"),
    M("afc_mj/control/projection.py", "return self.bound + self.delta", "return self.bound",
      "invariant ball of (35) without delta"),
    # --- force feedback (23)
    M("afc_mj/control/force.py", "self._gain = self.k_lambda / (1.0 + self.k_lambda)",
      "self._gain = self.k_lambda / (2.0 + self.k_lambda)", "implicit gain k/(2+k)"),
    M("afc_mj/control/force.py", "e_hat = lam_measured - self._last_command",
      "e_hat = lam_measured + self._last_command", "sign in the estimate of e"),
    M("afc_mj/control/force.py", "lam_c = lam_d - self.k_lambda * (lam_measured - lam_d)",
      "lam_c = lam_d + self.k_lambda * (lam_measured - lam_d)", "sign of the literal law"),
    M("afc_mj/control/force.py", "lam_c = np.array(lam_d, dtype=float)", "lam_c = np.zeros_like(lam_d)",
      "no feedforward before the first measurement"),
    # --- fuzzy basis (2) and the partitioned approximator (51)-(53)
    M("afc_mj/control/fuzzy.py", "return np.where(z >= 0, r, e * r)", "return np.where(z >= 0, e * r, r)",
      "logistic tails swapped"),
    M("afc_mj/control/fuzzy.py", "out[self._gau] = np.exp(-self._s_gau * u * u)",
      "out[self._gau] = np.exp(-self._s_gau * u * u / 2)", "gaussian width"),
    M("afc_mj/control/fuzzy.py", "return mu / mu.sum()", "return mu / mu.max()", "basis not normalized"),
    M("afc_mj/control/fuzzy.py", "ms += [Membership(\"gaussian\", float(c), gaussian_scale / h**2,",
      "ms += [Membership(\"gaussian\", float(c), gaussian_scale / h,", "default gaussian slope"),
    M("afc_mj/control/approximator.py", "vals = np.multiply.outer(zeta2, y_c).ravel()",
      "vals = np.multiply.outer(zeta1, y_c).ravel()", "C block uses zeta1"),
    M("afc_mj/control/approximator.py", "vals = np.multiply.outer(zeta1, y_m).ravel()",
      "vals = np.multiply.outer(zeta2, y_m).ravel()", "M block uses zeta2"),
    M("afc_mj/control/approximator.py", "cols = start + k * n * rules + i * rules + r",
      "cols = start + i * kappa * rules + k * rules + r", "column layout of a block",
      ""),
    M("afc_mj/control/regressors.py", "[0.0, (l2**2 + l1 * l2 * c2) * z1 + l1 * l2 * s2 * v * z2 + l2 * g * c12]",
      "[0.0, (l2**2 + l1 * l2 * c2) * z1 + l1 * l2 * s2 * v * z1 + l2 * g * c12]", "Case 5 Y22 with zeta1"),
    M("afc_mj/control/regressors.py", "[l1**2 * z1 + l1 * g * c1,", "[l1**2 * z1 - l1 * g * c1,",
      "sign of gravity in Case 5 Y11"),
    M("afc_mj/control/regressors.py", "return np.diag(zeta1)", "return np.diag(zeta2)",
      "Example 2 regressor uses zeta2"),
    M("afc_mj/control/build.py", "(c - 2 * max(a, 0.5), c + 2 * max(a, 0.5)),",
      "(c - 3 * max(a, 0.5), c + 3 * max(a, 0.5)),", "default position range (Remark 6.1)"),
    # --- plants and geometry
    M("afc_mj/physics/geometry.py", "L[dep] = -np.linalg.solve(J2, J1)", "L[dep] = np.linalg.solve(J2, J1)",
      "sign of -J2^-1 J1 in L (8)"),
    M("afc_mj/physics/holonomic.py", "\"lambda\": force / s", "\"lambda\": force / (2 * s)",
      "lambda scale (length_squared units)"),
    M("afc_mj/physics/holonomic.py", "return np.array([2.0 * self._value(k) for k in range(len(self.eq_ids))])",
      "return np.array([1.0 * self._value(k) for k in range(len(self.eq_ids))])", "J = 2 l dl/dq scale"),
    M("afc_mj/physics/holonomic.py", "rate[0] = (dphi_dot / (2 * self.target(t)) if",
      "rate[0] = (-dphi_dot / (2 * self.target(t)) if", "sign of qd2(0) on the moving surface"),
    M("afc_mj/physics/holonomic.py", "return float(np.sqrt(base**2 + dphi))",
      "return float(np.sqrt(base**2 - dphi))", "sign of the surface perturbation (37)"),
    M("afc_mj/physics/rolling.py", "                f = -f\n", "                f = f\n",
      "force on the ground when the wheel is geom1",
      "the branch never runs on the bundled plants: MuJoCo lists the ground first in every "
      "rolling contact (the next mutation flips the force on the path that runs)"),
    M("afc_mj/physics/rolling.py", "lam[2 * k:2 * k + 2] = f[:2]", "lam[2 * k:2 * k + 2] = -f[:2]",
      "friction force on the ground instead of the wheel"),
    M("afc_mj/physics/rolling.py", "normal[k] = self._wrench[0]", "normal[k] = self._wrench[1]",
      "normal force read from a tangential component"),
    # --- task signals, the paper's table, metrics
    M("afc_mj/tasks.py", "first_half = (t % self.period) < 0.5 * self.period",
      "first_half = (t % self.period) >= 0.5 * self.period", "square wave halves swapped"),
    M("afc_mj/tasks.py", "return np.asarray(self.offset) + a * s, a * w * c, -a * w * w * s",
      "return np.asarray(self.offset) + a * s, a * w * c, a * w * w * s", "sign of qdd_d"),
    M("afc_mj/tasks.py", "return a * np.sin(w * t), a * w * np.cos(w * t)",
      "return a * np.sin(w * t), a * np.cos(w * t)", "surface rate without omega"),
    M("afc_mj/paper.py", "_arm(\"fuzzy\", 1.0, 10.0)", "_arm(\"fuzzy\", 1.0, 12.0)", "Case 1 k0"),
    M("afc_mj/paper.py", "lambda_d=(10.0,),", "lambda_d=(12.0,),", "lambda_d of Example 1"),
    M("afc_mj/paper.py", "disturbance=DisturbanceSpec(high=(0.5, 0.25, -0.25, -0.5), low=(0.0, -0.25, 0.25, 0.0),",
      "disturbance=DisturbanceSpec(high=(0.5, 0.25, 0.25, -0.5), low=(0.0, -0.25, -0.25, 0.0),",
      "d3 = +d2 in Example 2"),
    M("afc_mj/paper.py", "Membership(\"gaussian\", 0.0, 2.0, \"near 0\"),",
      "Membership(\"gaussian\", 0.0, 1.0, \"near 0\"),", "a membership slope of Fig. 5(a)"),
    M("afc_mj/paper.py", "surface=SurfaceSpec(amplitude=0.2, omega=3.0)", "surface=SurfaceSpec(amplitude=0.2, omega=2.0)",
      "perturbation frequency"),
    M("afc_mj/report/metrics.py", "last = t >= t[-1] + meta[\"control_dt\"] - meta[\"window\"]",
      "last = t >= t[-1] + meta[\"control_dt\"] - 2 * meta[\"window\"]", "evaluation window doubled"),
]


# The tests that exercise the mutated modules (the CLI corpus, rendering, studies and the
# suite exercise them only through these, and take most of the suite's time).
TESTS = ["tests/test_fuzzy_projection.py", "tests/test_compiled.py", "tests/test_paper_table.py",
         "tests/test_example1_claims.py", "tests/test_example2_claims.py", "tests/test_force_law.py",
         "tests/test_arm_physics.py", "tests/test_wheel_physics.py", "tests/test_geometry.py",
         "tests/test_specs.py", "tests/test_custom_controller.py", "tests/test_realism.py",
         "tests/test_cli.py"]


def run_one(mut: Mutation, timeout: float) -> tuple[str, float, str]:
    path = ROOT / mut.file
    original = path.read_bytes()
    text = original.decode()
    count = text.count(mut.old)
    if count != 1:
        return "stale", 0.0, f"snippet found {count} times"
    t0 = time.perf_counter()
    try:
        path.write_text(text.replace(mut.old, mut.new))
        try:
            r = subprocess.run([sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider",
                                "--no-header", *TESTS], cwd=ROOT, capture_output=True, text=True,
                               timeout=timeout)
        except subprocess.TimeoutExpired:
            return "killed", time.perf_counter() - t0, "timeout"
        lines = [ln for ln in r.stdout.splitlines() if ln.startswith("FAILED") or ln.startswith("ERROR")]
        status = "survived" if r.returncode == 0 else "killed"
        return status, time.perf_counter() - t0, lines[0] if lines else ""
    finally:
        path.write_bytes(original)


def _interrupt(signum, frame):
    raise KeyboardInterrupt  # unwinds through run_one's finally: the file is restored


def main() -> int:
    signal.signal(signal.SIGTERM, _interrupt)
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--only", default="", help="run mutations whose file or description contains this")
    ap.add_argument("--json", type=Path, help="write the results as JSON")
    ap.add_argument("--timeout", type=float, default=600.0, help="seconds per mutant")
    args = ap.parse_args()
    muts = [m for m in MUTATIONS if args.only in m.file or args.only in m.what]
    results = []
    for m in muts:
        status, seconds, detail = run_one(m, args.timeout)
        if status == "survived" and m.equivalent:
            status = "equivalent"
        results.append({"file": m.file, "what": m.what, "status": status, "seconds": round(seconds, 1),
                        "detail": detail or m.equivalent})
        print(f"{status:10s} {seconds:6.1f} s  {m.file}: {m.what}  {detail or m.equivalent}", flush=True)
    counted = [r for r in results if r["status"] in ("killed", "survived")]
    killed = sum(r["status"] == "killed" for r in counted)
    rate = killed / len(counted) if counted else float("nan")
    print(f"killed {killed} of {len(counted)} meaningful mutants ({100 * rate:.1f} %); "
          f"{sum(r['status'] == 'equivalent' for r in results)} equivalent, "
          f"{sum(r['status'] == 'stale' for r in results)} stale")
    if args.json:
        args.json.write_text(json.dumps({"kill_rate": rate, "results": results}, indent=1))
    return 0 if all(r["status"] != "stale" for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())

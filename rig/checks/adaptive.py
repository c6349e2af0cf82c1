"""Do the adaptive plans find what a dense grid finds, in fewer trials? A check on the twin.

The twin hides a helical spring 30 % stiffer than Table 2 (k = 1.3 × 62 N/m), its other
parameters scattered by 3 % once per seed and its friction drawn afresh for every trial;
each trial is integrated directly (``rig.adaptive.twin_trial``). The prior is the uncorrected
Table 2 model with the coil's time constant.

- ``max_velocity`` over T = 20–60 ms at D = 0.8, 6.8 mN with ``budget = 12`` against a
  21-trial grid over the same box: the check passes a seed when the twin's mean velocity
  at the adaptive optimum (``TRUTH_REPEATS`` fresh trials) is at least 95 % of the mean at
  the grid's best trial; beside it, the optimum's own reported velocity against the grid's
  best measured trial (a maximum of 21 noisy trials, biased high).
- ``boundary`` on the Fig. 16 box (T = 20–80 ms, D = 0.2–0.8, 6.8 mN, ``budget = 30``):
  the measured label is the twin's contact truth (the magnet touching an end stop after
  the settling time); its truth D*(T) is a bisection on the twin to 0.0025 in duty.

Beside each seed's ratios it prints the number of distinct settings the adaptive plan
ran. Figures go to ``--out``. Runs a few minutes on 2 cores (``--workers 2`` runs two
seeds at a time).

    python -m rig.checks.adaptive [--seeds 10] [--boundary-seeds 3] [--workers 1] [--out adaptive-check]
"""

from __future__ import annotations

import argparse
import math
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rig.engine.plan import Plan, Prior, TrialSpec, parse_plan, procedure
from rig.ports.prediction import ModelPredictor
from rig.adaptive.twin_trial import twin_result
from sim_bench.coil import CoilDrive
from sim_bench.params import ModelParams
from sim_bench.world import WorldConfig, scattered

STIFFER = 1.3
TRUTH_REPEATS = 6
TRIAL = {"duration_s": 1.6, "settle_s": 0.4, "rest_s": 0.3}
BOUNDARY_TRIAL = {"duration_s": 1.5, "settle_s": 0.5, "rest_s": 0.5}
TRUTH_TOLERANCE = 0.0025


def hidden_params(seed: int) -> ModelParams:
    """The twin's hidden physics for ``seed``: Table 2 with k × 1.3, k, c, μ, k1, k2 scattered by 3 %."""
    nominal = ModelParams(k=STIFFER * ModelParams().k)
    drawn = scattered(nominal, 0.03, seed)
    mu = drawn.static_friction / ((drawn.m_magnet + drawn.m_capsule) * nominal.g)
    return nominal.model_copy(update={"k": drawn.k, "c": drawn.c, "k1": drawn.k1, "k2": drawn.k2, "mu": mu})


@dataclass
class HiddenTwin:
    """A twin of fixed hidden physics whose friction is drawn afresh for every trial."""

    params: ModelParams
    seed: int
    trials: int = 0
    coil: CoilDrive = field(default_factory=CoilDrive)

    def measure(self, trial: TrialSpec) -> dict:
        """The trial's ``/trial/result`` row on this twin."""
        self.trials += 1
        config = WorldConfig(params=self.params, scatter=0.0, seed=self.seed * 100_000 + self.trials)
        return twin_result(trial, config, self.coil)

    def mean_velocity(self, period: float, duty: float, force: float, repeats: int) -> float:
        """Mean v_avg [mm/s] of ``repeats`` fresh trials at a setting (TRIAL's length)."""
        trial = TrialSpec(0, 0, 0, period, duty, force, math.ceil(TRIAL["duration_s"] / period - 1e-9),
                          TRIAL["settle_s"], 0.0)
        return float(np.mean([self.measure(trial)["velocity_mm_s"] for _ in range(repeats)]))


def run(plan: Plan, prior: Prior, twin: HiddenTwin) -> tuple[list[dict], dict]:
    """Run ``plan``'s procedure on ``twin``: every result row, and what it concluded."""
    steps = procedure(plan, prior)
    results: list[dict] = []
    try:
        trial = next(steps)
        while True:
            results.append(twin.measure(trial))
            trial = steps.send(results[-1])
    except StopIteration as end:
        return results, end.value


def velocity_plans(seed: int) -> tuple[Plan, Plan]:
    """The adaptive plan and the 21-trial grid over T = 20–60 ms at D = 0.8, 6.8 mN."""
    defaults = {"duty": 0.8, "force_mN": 6.8, **TRIAL}
    adaptive = parse_plan({"name": "fastest", "defaults": defaults,
                           "adaptive": {"objective": "max_velocity", "period_ms": [20.0, 60.0], "budget": 12, "seed": seed}})
    grid = parse_plan({"name": "grid", "defaults": defaults, "grid": {"period_ms": {"start": 20.0, "stop": 60.0, "step": 2.0}}})
    return adaptive, grid


@dataclass(frozen=True)
class VelocityOutcome:
    """One seed of the ``max_velocity`` check (edge units)."""

    seed: int
    adaptive: list[dict]
    grid: list[dict]
    optimum: dict
    grid_best: dict
    optimum_truth_mm_s: float
    grid_best_truth_mm_s: float

    @property
    def ratio(self) -> float:
        """Twin mean at the adaptive optimum over the twin mean at the grid's best trial."""
        return self.optimum_truth_mm_s / self.grid_best_truth_mm_s

    @property
    def measured_ratio(self) -> float:
        """The optimum's reported velocity over the grid's best measured trial."""
        return self.optimum["velocity_mm_s"] / self.grid_best["velocity_mm_s"]

    @property
    def settings(self) -> int:
        """Distinct settings among the adaptive plan's trials."""
        return len({row["setting"] for row in self.adaptive})


def velocity_check(seed: int, prior: Prior) -> VelocityOutcome:
    """Run the adaptive plan and the grid on the twin of ``seed`` and compare them."""
    twin = HiddenTwin(hidden_params(seed), seed)
    adaptive, grid = velocity_plans(seed)
    chosen, outcome = run(adaptive, prior, twin)
    dense, _ = run(grid, prior, twin)
    optimum = outcome["optimum"]
    best = max(dense, key=lambda row: row["velocity_mm_s"])
    truth = [twin.mean_velocity(row["period_ms"] * 1e-3, row["duty"], row["force_mN"] * 1e-3, TRUTH_REPEATS)
             for row in (optimum, best)]
    return VelocityOutcome(seed, chosen, dense, optimum, best, truth[0], truth[1])


def boundary_plan(seed: int) -> Plan:
    """The ``boundary`` plan on the Fig. 16 box."""
    return parse_plan({"name": "grazing", "defaults": {"force_mN": 6.8, **BOUNDARY_TRIAL},
                       "adaptive": {"objective": "boundary", "regime": "impacting", "period_ms": [20.0, 80.0],
                                    "duty": [0.2, 0.8], "budget": 30, "seed": seed}})


def truth_boundary(twin: HiddenTwin, period: float, low: float, high: float) -> float | None:
    """The twin's D*(T) at ``period`` [s] in [low, high] by bisection on its contacts to
    TRUTH_TOLERANCE; None when both ends of the range have the same label."""
    force = 6.8e-3

    def touches(duty: float) -> bool:
        trial = TrialSpec(0, 0, 0, period, duty, force, math.ceil(BOUNDARY_TRIAL["duration_s"] / period - 1e-9),
                          BOUNDARY_TRIAL["settle_s"], 0.0)
        return twin.measure(trial)["impacting_measured"]

    at_low = touches(low)
    if touches(high) == at_low:
        return None
    while high - low > TRUTH_TOLERANCE:
        middle = 0.5 * (low + high)
        low, high = (middle, high) if touches(middle) == at_low else (low, middle)
    return 0.5 * (low + high)


@dataclass(frozen=True)
class BoundaryOutcome:
    """One seed of the ``boundary`` check: the trials, the found and the true D*(T)."""

    seed: int
    trials: list[dict]
    found: list[dict]
    truth: list[float | None]

    @property
    def errors(self) -> list[float]:
        """|found − true| D* per column where both exist; inf where only one of them does."""
        return [abs(point["duty"] - true) if point["duty"] is not None and true is not None
                else 0.0 if point["duty"] is None and true is None else math.inf
                for point, true in zip(self.found, self.truth)]


def boundary_check(seed: int, prior: Prior) -> BoundaryOutcome:
    """Run the boundary plan on the twin of ``seed`` and bisect the twin's truth per column."""
    twin = HiddenTwin(hidden_params(seed), seed)
    plan = boundary_plan(seed)
    trials, outcome = run(plan, prior, twin)
    low, high = plan.adaptive.duty
    truth = [truth_boundary(twin, point["period_ms"] * 1e-3, low, high) for point in outcome["boundary"]]
    return BoundaryOutcome(seed, trials, outcome["boundary"], truth)


def velocity_figure(outcome: VelocityOutcome, prior: Prior, path: Path) -> None:
    """V_avg against T: the prior, the twin's mean, the grid, the adaptive trials in order, the optimum."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    periods = np.linspace(20.0, 60.0, 81)
    twin = HiddenTwin(hidden_params(outcome.seed), outcome.seed + 7919)
    figure, axes = plt.subplots(figsize=(8, 4.5))
    axes.plot(periods, [prior(p * 1e-3, 0.8, 6.8e-3).velocity * 1e3 for p in periods], color="tab:blue",
              label="prior: Table 2 model (k = 62 N/m)")
    axes.plot(periods[::2], [twin.mean_velocity(p * 1e-3, 0.8, 6.8e-3, 3) for p in periods[::2]], color="0.3",
              lw=1, label="twin (k = 80.6 N/m), mean of 3 trials")
    axes.plot([r["period_ms"] for r in outcome.grid], [r["velocity_mm_s"] for r in outcome.grid], "s", color="0.6",
              ms=5, label="21-trial grid")
    chosen = outcome.adaptive
    axes.plot([r["period_ms"] for r in chosen], [r["velocity_mm_s"] for r in chosen], "o", color="tab:red",
              label="adaptive trials (in order)")
    orders: dict[int, list[int]] = {}
    for order, row in enumerate(chosen, 1):
        orders.setdefault(row["setting"], []).append(order)
    for setting, numbers in orders.items():
        row = next(r for r in chosen if r["setting"] == setting)
        axes.annotate(",".join(map(str, numbers)), (row["period_ms"], row["velocity_mm_s"]), textcoords="offset points",
                      xytext=(4, 4), fontsize=8, color="tab:red")
    optimum = outcome.optimum
    axes.errorbar([optimum["period_ms"]], [optimum["velocity_mm_s"]], yerr=[1.96 * optimum["velocity_uncertainty_mm_s"]],
                  fmt="*", ms=14, color="gold", mec="k", label="adaptive optimum (95 %)")
    axes.set(xlabel="T [ms]", ylabel="V_avg [mm/s]",
             title=f"max_velocity, D = 0.8, P_d = 6.8 mN, seed {outcome.seed}: {len(chosen)} trials, "
                   f"{outcome.ratio:.1%} of the grid's best")
    axes.legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def boundary_figure(outcome: BoundaryOutcome, prior: Prior, path: Path) -> None:
    """The (T, D) plane: the prior's impacting region, the trials in order with their
    labels, the found D*(T) with its bracket and the twin's truth."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    periods, duties = np.linspace(20.0, 80.0, 61), np.linspace(0.2, 0.8, 61)
    impacting = np.array([[prior(p * 1e-3, d, 6.8e-3).impacting for p in periods] for d in duties], dtype=float)
    figure, axes = plt.subplots(figsize=(8, 5))
    axes.contourf(periods, duties, impacting, levels=[-0.5, 0.5, 1.5], colors=["white", "#dde8f5"])
    axes.plot([], [], "s", color="#dde8f5", ms=10, label="prior: impacting")
    hits = [r for r in outcome.trials if r["impacting_measured"]]
    misses = [r for r in outcome.trials if not r["impacting_measured"]]
    axes.plot([r["period_ms"] for r in hits], [r["duty"] for r in hits], "^", color="tab:green", label="trial: impacting")
    axes.plot([r["period_ms"] for r in misses], [r["duty"] for r in misses], "s", color="tab:red", label="trial: not impacting")
    for order, row in enumerate(outcome.trials, 1):
        axes.annotate(str(order), (row["period_ms"], row["duty"]), textcoords="offset points", xytext=(4, 3), fontsize=7)
    found = [p for p in outcome.found if p["duty"] is not None]
    axes.errorbar([p["period_ms"] for p in found], [p["duty"] for p in found],
                  yerr=[[p["duty"] - p["duty_bracket"][0] for p in found], [p["duty_bracket"][1] - p["duty"] for p in found]],
                  fmt="D", color="k", mfc="gold", capsize=4, label="found D*(T) and its bracket")
    true = [(p["period_ms"], t) for p, t in zip(outcome.found, outcome.truth) if t is not None]
    axes.plot([t[0] for t in true], [t[1] for t in true], "x", color="tab:purple", ms=10, mew=2, label="twin's D*(T)")
    axes.set(xlabel="T [ms]", ylabel="D", ylim=(0.18, 0.82),
             title=f"boundary (impacting), P_d = 6.8 mN, seed {outcome.seed}: {len(outcome.trials)} trials, "
                   f"worst error {max(outcome.errors):.3f}")
    axes.legend(fontsize=8, loc="lower right")
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def table2_prior() -> Prior:
    """The uncorrected Table 2 model's steady state with the coil's time constant."""
    predictor = ModelPredictor(ModelParams())
    predictor.warm_up()
    time_constant = CoilDrive().time_constant
    return lambda period, duty, force: predictor.predict(period, duty, force, time_constant)


_worker_prior: Prior | None = None


def _start_worker() -> None:
    """Give a worker process its own Table 2 prior."""
    global _worker_prior
    _worker_prior = table2_prior()


def _velocity_seed(seed: int) -> VelocityOutcome:
    """The ``max_velocity`` check of ``seed`` in a worker."""
    return velocity_check(seed, _worker_prior)


def _boundary_seed(seed: int) -> BoundaryOutcome:
    """The ``boundary`` check of ``seed`` in a worker."""
    return boundary_check(seed, _worker_prior)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m rig.checks.adaptive", description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10, help="twin seeds of the max_velocity check (default 10)")
    parser.add_argument("--boundary-seeds", type=int, default=3, help="twin seeds of the boundary check (default 3)")
    parser.add_argument("--workers", type=int, default=1, help="seeds run at a time, one process each (default 1)")
    parser.add_argument("--out", type=Path, default=Path("adaptive-check"), help="folder of the figures")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    prior = table2_prior()
    with ProcessPoolExecutor(max(args.workers, 1), initializer=_start_worker) as pool:
        outcomes = list(pool.map(_velocity_seed, range(args.seeds)))
        results = list(pool.map(_boundary_seed, range(args.boundary_seeds)))

    print("max_velocity, T = 20-60 ms, D = 0.8, 6.8 mN, twin k = 1.3 x 62 N/m, budget 12 against a 21-trial grid")
    print(" seed  trials  settings  optimum T [ms]  v [mm/s]   grid best T  v [mm/s]   twin mean there: optimum / grid  ratio  measured ratio")
    for o in outcomes:
        print(f" {o.seed:4d}  {len(o.adaptive):6d}  {o.settings:8d}  {o.optimum['period_ms']:14.1f}  "
              f"{o.optimum['velocity_mm_s']:5.2f}±{o.optimum['velocity_uncertainty_mm_s']:.2f}  "
              f"{o.grid_best['period_ms']:11.1f}  {o.grid_best['velocity_mm_s']:8.2f}   "
              f"{o.optimum_truth_mm_s:15.2f} / {o.grid_best_truth_mm_s:.2f}  {o.ratio:6.1%}  {o.measured_ratio:14.1%}")
        print("       trials (T [ms]: v [mm/s]): " + ", ".join(f"{r['period_ms']:.1f}: {r['velocity_mm_s']:.2f}" for r in o.adaptive))
    passed = sum(o.ratio >= 0.95 for o in outcomes)
    print(f"reached >= 95 % of the grid's best in {passed} of {len(outcomes)} seeds (required: 9 of 10); "
          f"by the measured values in {sum(o.measured_ratio >= 0.95 for o in outcomes)} of {len(outcomes)}; "
          f"distinct settings per seed: {', '.join(str(o.settings) for o in outcomes)}")
    velocity_figure(outcomes[0], prior, args.out / "max_velocity.png")
    print(f"figure: {args.out / 'max_velocity.png'}")

    print("\nboundary (impacting), T = 20-80 ms, D = 0.2-0.8, 6.8 mN, budget 30; label: the twin's contact truth")
    for o in results:
        columns = ", ".join(f"{p['period_ms']:g} ms: " + ("none" if p["duty"] is None else f"{p['duty']:.3f}")
                            + " / " + ("none" if t is None else f"{t:.3f}") for p, t in zip(o.found, o.truth))
        print(f" seed {o.seed}: {len(o.trials)} trials, worst |D* - truth| = {max(o.errors):.3f}; found / truth: {columns}")
    good = sum(max(o.errors) <= 0.03 and len(o.trials) <= 30 for o in results)
    print(f"within 0.03 of the truth in every column with <= 30 trials in {good} of {len(results)} seeds")
    boundary_figure(results[0], prior, args.out / "boundary.png")
    print(f"figure: {args.out / 'boundary.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

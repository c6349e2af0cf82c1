"""``capsule-rig identify``: model parameters fitted to recorded campaigns."""

from __future__ import annotations

import argparse
import json
import sys

from rig.cli.data_folder import add_data_option, data_folder


def _error(message: str) -> int:
    print(f"capsule-rig identify: error: {message}", file=sys.stderr)
    return 2


def _table(result: dict) -> str:
    lines = [f"friction law: {result['friction_law']} ({result['information_criteria']['evidence']})"]
    for name, entry in result["parameters"].items():
        if entry["identifiable"]:
            low, high = entry["interval95"]
            spread = f", trial to trial ± {entry['spread']:.2g}" if entry.get("per_trial") else ""
            lines.append(f"  {name:18s} {entry['value']:.6g} ± {entry['uncertainty']:.2g} {entry['unit']}  "
                         f"(95 %: {low:.6g} .. {high:.6g}{spread})")
        else:
            lines.append(f"  {name:18s} not identifiable: {entry['reason']}")
    lines.append(f"rms {result['rms_mm']:.4f} mm over {result['trials']} trials, chi2/dof {result['chi2_per_dof']:.2f}, "
                 f"converged: {result['converged']} ({result['starts_agreeing']} starts agree)")
    predictable = result["predictable"]
    if predictable["trials_cut"]:
        cut = ", ".join(f"{h['trial']} from {h['beyond_s']:.2f} s" if not h["left_out"] else f"{h['trial']} left out"
                        for h in predictable["trials_cut"])
        lines.append(f"fitted {predictable['used']} of {predictable['residuals']} residuals: trials beyond the model's "
                     f"predictability horizon {cut}")
    if result["heldout_rms_mm_s"] is not None:
        lines.append(f"held-out settings ({result['heldout_folds']}-fold): V_avg rms {result['heldout_rms_mm_s']:.3f} mm/s "
                     f"identified, {result['heldout_rms_before_mm_s']:.3f} mm/s before")
    return "\n".join(lines)


def _run(args: argparse.Namespace, parser) -> int:
    from calibration import CalibrationError
    from rig.data.campaign_comparison import file_calibration, recorded_calibration
    from rig.cli.model import ArgumentError, _executor
    from rig.identification.fit import IdentificationError, check_free
    from rig.identification.data import campaign_histories
    from rig.identification.save import save_identified
    from rig.data.store import NoDataFolder, RunStore, UnknownCampaign

    free = [name.strip() for name in args.free.split(",") if name.strip()]
    per_trial = [name.strip() for name in (args.per_trial or "").split(",") if name.strip()]
    try:
        check_free(free, args.friction or "velocity", per_trial)
        if args.workers is not None and (not args.workers.isdigit() or int(args.workers) < 1):
            raise IdentificationError(f"--workers: {args.workers!r} must be a whole number >= 1")
        store = RunStore(data_folder(args, "identify"), create=False)
        trials = [t for campaign in args.ids for t in campaign_histories(store, campaign)]
        if args.calibration is not None:
            calibration = file_calibration(args.calibration)
        else:
            calibration = recorded_calibration(store.campaign(args.ids[0]).mcap_path)
    except (ValueError, ArgumentError, UnknownCampaign, NoDataFolder, CalibrationError) as error:
        return _error(str(error))
    try:
        client, executor = _executor(args)
    except ArgumentError as error:
        return _error(str(error))
    try:
        result = _identify(trials, calibration, free, per_trial, args, executor)
    except IdentificationError as error:
        return _error(str(error))
    finally:
        if client is not None:
            client.close()
    document = result.to_json()
    if args.save is not None:
        try:
            save_identified(args.save, result)
        except (CalibrationError, OSError) as error:
            return _error(f"--save {args.save}: {error}")
    print(json.dumps(document, indent=2) if args.json else _table(document))
    return 0


def _identify(trials, calibration, free, per_trial, args, executor):
    from concurrent.futures import ProcessPoolExecutor

    from rig.identification.identified import identify
    from rig.identification.inline_executor import InlineExecutor

    def run(pool):
        return identify(trials, calibration.params, free, pool, args.friction, args.bootstrap, args.folds, args.seed,
                        calibration.uncertainties, per_trial)

    if executor is not None:
        return run(executor)
    workers = None if args.workers is None else int(args.workers)
    with InlineExecutor() if workers == 1 else ProcessPoolExecutor(max_workers=workers) as pool:
        return run(pool)


def register(commands: argparse._SubParsersAction) -> None:
    identify = commands.add_parser(
        "identify", help="fit model parameters to recorded campaigns",
        description="Fit the named model parameters to the displacement histories of recorded campaigns (each trial "
                    "simulated from rest with its delivered excitation at its frames' times, residuals weighted by the "
                    "tracker's per-frame uncertainty); global search, then least squares; uncertainty from the Jacobian "
                    "checked by a bootstrap over trials; friction law by BIC; k-fold error on held-out settings.")
    identify.add_argument("ids", nargs="+", metavar="ID", help="campaign ids")
    identify.add_argument("--free", required=True, metavar="NAMES",
                          help="comma-separated: ModelParams fields (k, mu, c, ...), force_scale, and with the velocity "
                               "law friction_gain, friction_exponent, friction_offset")
    identify.add_argument("--per-trial", metavar="NAMES",
                          help="comma-separated free parameters that take their own value in every trial (mu: the "
                               "intestine differs wherever the capsule is put down); their mean and spread are reported")
    identify.add_argument("--friction", choices=("coulomb", "velocity"),
                          help="fit this friction law only (default: both, the lower BIC reported)")
    add_data_option(identify)
    identify.add_argument("--calibration", help="start from this calibration file (default: the one recorded with the first campaign)")
    identify.add_argument("--save", metavar="FILE", help="write the identified values into this calibration file")
    identify.add_argument("--bootstrap", type=int, default=20, metavar="N", help="bootstrap resamples over trials (default 20; 0: none)")
    identify.add_argument("--folds", type=int, default=5, metavar="K", help="folds over settings for the held-out error (default 5)")
    identify.add_argument("--seed", type=int, default=0, help="seed of the search and the bootstrap")
    workers = identify.add_mutually_exclusive_group()
    workers.add_argument("--workers", metavar="N", help="local worker processes (default: one per core)")
    workers.add_argument("--dask", metavar="ADDRESS", help="dask.distributed scheduler address, e.g. tcp://host:8786")
    identify.add_argument("--json", action="store_true", help="print one JSON object")
    identify.set_defaults(handler=_run)

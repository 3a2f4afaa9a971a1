"""``pamarm tune``: optimise a brake law's free parameter over a scenario set, with its robustness."""

from __future__ import annotations

import json
import math
import sys

from pamarm.commands.common import add_rig_options, rig_from_args


def _weights(text: str):
    import argparse

    try:
        w = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected three comma-separated numbers (J_v, J_e, settling), got {text!r}") from None
    if len(w) != 3:
        raise argparse.ArgumentTypeError(f"expected three comma-separated numbers (J_v, J_e, settling), got {text!r}")
    return w


def add_parser(sub) -> None:
    from pamarm.control.registry import LAWS, describe_laws

    tunable = tuple(k for k, law in LAWS.items() if law.free)
    p = sub.add_parser(
        "tune", help="tune a brake law's free parameter over a scenario set",
        description="Optimise a brake law's free parameter (theta_alpha for the energy law) for a weighted objective "
                    "of brake-off-normalised J_v, J_e and settling time averaged over a scenario set (default: the "
                    "compare set), by a grid landscape refined with bounded Brent search (scipy.optimize); report "
                    "the optimum, the landscape and the spread of the per-scenario optima. --target, --stiffness and --load "
                    "change the rig's own case (the one --paper tunes).")
    add_rig_options(p, controller=False)
    p.add_argument("--law", default="energy", choices=tunable, metavar="NAME",
                   help=f"brake law to tune (default: energy): {describe_laws(exclude=('none',))}")
    p.add_argument("--param", metavar="KEY", help="controller key to tune (default: the law's first free parameter)")
    p.add_argument("--scenarios", metavar="FILE", help="TOML file of [[scenario]] tables (as for pamarm compare)")
    p.add_argument("--paper", action="store_true", help="tune on the rig's own case (the paper's) only")
    p.add_argument("--weights", type=_weights, default=(1.0, 1.0, 0.0), metavar="WV,WE,WS",
                   help="weights of J_v/off, J_e/off and t_s/off (default 1,1,0)")
    p.add_argument("--points", type=int, default=17, metavar="N", help="grid points of the landscape (default 17)")
    p.add_argument("--lower", type=float, metavar="X", help="lower bound, in the parameter's display unit (deg for angles)")
    p.add_argument("--upper", type=float, metavar="X", help="upper bound, in the parameter's display unit")
    p.add_argument("--out", metavar="DIR", help="write tune.json, landscape.csv and landscape.png")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object on stdout")
    p.add_argument("--no-plot", action="store_true", help="with --out, skip landscape.png")
    p.set_defaults(func=run)


def run(args) -> int:
    from pamarm.commands.compare import progress_printer
    from pamarm.control.registry import get_law
    from pamarm.io.output import atomic_write_text, json_safe, prepare_dir
    from pamarm.params import ParameterError
    from pamarm.study import tune as T
    from pamarm.study.scenarios import default_scenarios, load_scenarios
    from pamarm.study.tables import csv_text

    rig = rig_from_args(args)
    if args.paper and args.scenarios:
        raise ParameterError("--paper and --scenarios exclude each other")
    if args.paper:
        scenarios = default_scenarios(rig)[:1]
    elif args.scenarios:
        scenarios = load_scenarios(args.scenarios)
    else:
        scenarios = None
    fps = get_law(args.law).free
    fp = next((p for p in fps if p.key == args.param), fps[0] if fps else None) if fps else None
    scale = fp.scale if fp is not None else 1.0
    for name in ("lower", "upper"):
        v = getattr(args, name)
        if v is not None and not math.isfinite(v):
            raise ParameterError(f"--{name} {v}: expected a finite number")
    lower = args.lower / scale if args.lower is not None else None
    upper = args.upper / scale if args.upper is not None else None
    if args.out:
        out = prepare_dir(args.out, ("tune.json", "landscape.csv", "landscape.png"))
    result = T.tune(rig, scenarios, args.law, args.param, weights=args.weights, points=args.points, lower=lower,
                    upper=upper, progress=progress_printer("tune", estimate=True))
    doc = json_safe(dict(result.to_dict(), command=["pamarm", *sys.argv[1:]]))
    if args.out:
        atomic_write_text(out / "tune.json", json.dumps(doc, indent=2) + "\n")
        header = [f"{result.parameter.key}_{result.parameter.unit.replace(' ', '').replace('/', '_per_')}",
                  "set_objective", *[s.name for s in result.scenarios]]
        rows = [[result.parameter.display(x), result.set_objective[i], *result.landscape[:, i]]
                for i, x in enumerate(result.grid)]
        atomic_write_text(out / "landscape.csv", csv_text(header, rows))
        if not args.no_plot:
            from pamarm.plotting import save_figure

            save_figure(T.landscape_figure(result), out / "landscape.png")
    if args.json:
        sys.stdout.write(json.dumps(doc) + "\n")
    else:
        fp, s = result.parameter, result.spread()
        sys.stdout.write(
            f"{result.law} law, {fp.symbol} over {len(result.scenarios)} scenario(s), objective "
            f"{result.weights[0]:g} J_v/off + {result.weights[1]:g} J_e/off + {result.weights[2]:g} t_s/off:\n"
            f"  optimum {fp.symbol} = {fp.display(result.optimum):.4g} {fp.unit} (objective {result.optimum_objective:.4f}); "
            f"rig value {fp.display(result.default):.4g} {fp.unit} (objective {result.default_objective:.4f})\n"
            f"  per-scenario optima: median {s['median']:.4g}, mean {s['mean']:.4g} +- {s['std']:.3g}, "
            f"range [{s['min']:.4g}, {s['max']:.4g}] {fp.unit}; mean regret of the set optimum "
            f"{float(result.regret.mean()):.4f}, worst {float(result.regret.max()):.4f}\n"
            f"  {result.evaluations} runs\n")
    return 0

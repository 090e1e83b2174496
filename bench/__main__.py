"""``python -m bench``: run the benchmark, print the tables, write the JSON.

python -m bench                  # tubes of 10k, 50k, 100k vertices and igea (minutes)
python -m bench --quick          # 2k and 5k tubes, fewer repeats, no scan (seconds)
python -m bench --large          # and a 1M tube: arap binds, naive and arap drag updates (+reduced)
python -m bench --sizes 20000 --repeats 7 --out out/bench-20k.json
python -m bench --sizes 50000 --no-scan --phases 'project*.bind_naive' blender.bind \
    --compare-backend cholmod --no-convergence  # one phase, auto against cholmod
"""

import argparse
import json
import pathlib

from .report import render
from .run import FULL_SIZES, LARGE_SIZE, QUICK_SIZES, Options, run


def options_from(arguments=None):
    parser = argparse.ArgumentParser(prog="python -m bench", description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="small tubes, few repeats, no scan")
    parser.add_argument("--sizes", type=int, nargs="+", help="tube vertex counts")
    parser.add_argument("--large", action="store_true",
                        help=f"also a {LARGE_SIZE:,}-vertex tube")  # fmt: skip
    parser.add_argument("--large-size", type=int, default=LARGE_SIZE,
                        help="the large tier's vertex count")  # fmt: skip
    parser.add_argument("--repeats", type=int, help="samples per phase (median taken)")
    parser.add_argument("--bind-repeats", type=int, help="samples of binds/precomputations")
    parser.add_argument("--fast-repeats", type=int,
                        help="samples of the phases whose samples all stay under 2 s")  # fmt: skip
    parser.add_argument("--scan", action=argparse.BooleanOptionalAction, default=None,
                        help="include igea.ply from ../shared/meshes when present")  # fmt: skip
    parser.add_argument("--memory", action=argparse.BooleanOptionalAction, default=True,
                        help="peak memory per phase in fresh processes")  # fmt: skip
    parser.add_argument("--convergence", action=argparse.BooleanOptionalAction, default=True,
                        help="ARAP convergence on the Botsch–Sorkine bar and cactus")  # fmt: skip
    parser.add_argument("--phases", nargs="+", metavar="PATTERN",
                        help="only these system.phase keys (fnmatch patterns, e.g. "
                        "'project.bind_*' blender.bind)")  # fmt: skip
    parser.add_argument("--compare-backend", choices=("cholmod", "supernodal", "superlu"),
                        help="also measure the engine's phases with every factorization on "
                        "this backend, as system project@BACKEND")  # fmt: skip
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("out/bench.json"))
    parser.add_argument("--report", type=pathlib.Path, metavar="JSON",
                        help="measure nothing: print the tables of this earlier run")  # fmt: skip
    args = parser.parse_args(arguments)
    if args.report:
        return None, args.report
    quick = args.quick
    options = Options(
        sizes=tuple(args.sizes or (QUICK_SIZES if quick else FULL_SIZES)),
        scan=(not quick) if args.scan is None else args.scan,
        repeats=args.repeats or (3 if quick else 5),
        bind_repeats=args.bind_repeats or (1 if quick else 3),
        fast_repeats=args.fast_repeats or (5 if quick else 15),
        memory=args.memory,
        convergence=args.convergence,
        quick=quick,
        phases=tuple(args.phases) if args.phases else None,
        compare_backend=args.compare_backend,
        large=args.large,
        large_size=args.large_size,
    )
    for name in ("repeats", "bind_repeats", "fast_repeats"):
        if getattr(options, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be at least 1")
    if any(size < 100 for size in options.sizes):
        parser.error("--sizes must be at least 100 vertices")
    return options, args.out


def main(arguments=None):
    options, out = options_from(arguments)
    if options is None:
        print(render(json.loads(out.read_text())))
        return
    result = run(options)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1, allow_nan=False, default=_json_default))
    print(render(result))
    print(f"\nwritten: {out}")


def _json_default(value):
    raise TypeError(f"not JSON-serializable: {type(value).__name__}")


if __name__ == "__main__":
    main()

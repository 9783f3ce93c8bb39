"""``shipgrid bench``: the timed solver paths, beside do-mpc where installed, and the scaling."""

from __future__ import annotations

import argparse
import sys

from ..console import console
from ..errors import ShipgridError
from ..plots.labels import CENTRAL_CASE, LOCAL_CASE
from .folders import native_log, out_folder
from .options import Subcommands


def add_bench(sub: Subcommands) -> None:
    """Register ``bench`` on the subparsers ``sub`` of ``shipgrid``."""
    b = sub.add_parser("bench", help="benchmarks: solver paths beside do-mpc, scaling",
                       description="Time every NMPC solver path (and do-mpc, if installed: "
                                   f"pip install 'shipgrid[bench]') on {CENTRAL_CASE} and "
                                   f"{LOCAL_CASE} of the "
                                   "paper scenario, the scaling with the horizon and the grid "
                                   "size, and the whole 'shipgrid reproduce'. Writes "
                                   "bench.json and bench.md into --out.")
    b.add_argument("--out", metavar="DIR", default="bench", help="output folder (default bench)")
    b.add_argument("--parts", default="solvers,horizon,grid,reproduce",
                   help="comma-separated subset of solvers,horizon,grid,reproduce and, not "
                        "in the default, latency (the OPC UA round trip),network (the two-zone "
                        "ship),condensing (symbolic and structured on the paper's ship),qp "
                        "(the QP by its bounds first, or by qpOASES alone),process ('shipgrid "
                        "run paper --controller nmpc-central' as a process, and the import),scale "
                        "(cost against the ship's size: the zonal ship at 2-32 buses, "
                        "scale.png),reduced (the reduced prediction model against the full "
                        "one at 8-32 buses),estimation (the EKF and the MHE on paper, and "
                        "do-mpc's MHE and EKF on the same measurements)")
    b.add_argument("--solvers", help="comma-separated solver paths (default: all)")
    b.add_argument("--no-dompc", action="store_true", help="leave do-mpc out")
    b.add_argument("--quick", action="store_true", help="shorter horizon and grid sweeps")
    b.set_defaults(func=cmd_bench)


def cmd_bench(args: argparse.Namespace) -> int:
    """``shipgrid bench``."""
    import importlib.util

    from ..bench.suite import PARTS, markdown, run_suite, summary_ratios
    from ..controllers.solvers import parse_solver
    from ..output import atomic_write, write_json

    parts = [x.strip() for x in args.parts.split(",") if x.strip()]
    bad = [x for x in parts if x not in PARTS]
    if bad:
        raise ShipgridError(f"--parts: unknown part(s) {bad}; accepted: {list(PARTS)}")
    paths = None
    if args.solvers:
        paths = [parse_solver(x.strip(), "--solvers") for x in args.solvers.split(",")]
    out = out_folder(args.out)
    with_dompc = not args.no_dompc and importlib.util.find_spec("do_mpc") is not None
    if not args.no_dompc and not with_dompc:
        print("do-mpc is not installed (pip install 'shipgrid[bench]'); leaving it out",
              file=sys.stderr)
    with native_log(out, args):
        res = run_suite(parts=parts, paths=paths, with_dompc=with_dompc, quick=args.quick,
                        progress=lambda msg: print(f"[bench] {msg}", file=console(),
                                                   flush=True))
    res["ratios"] = summary_ratios(res)
    write_json(out / "bench.json", res)
    if "scale" in res:
        from ..bench.scale import scale_figure

        scale_figure(res["scale"], out / "scale.png")
    text = markdown(res)
    atomic_write(out / "bench.md", lambda fh: fh.write(text + "\n"))
    print(text)
    print("ratios:", res["ratios"])
    return 0

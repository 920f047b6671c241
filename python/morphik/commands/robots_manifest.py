"""`morphik robots-manifest OUT`: the catalogue's arms as a manifest (JSON) for the acceptance checks, each arm's
URDF, base, tip and DoF (`morphik.robots.write_manifest`)."""
from __future__ import annotations

from typing import Optional, Sequence

from . import Parser, main_of


def build_parser(prog: str = "morphik robots-manifest") -> Parser:
    ap = Parser(prog=prog, description=__doc__)
    ap.add_argument("out", help="manifest JSON to write")
    ap.add_argument("--dofs", type=int, nargs="+", default=[6, 7, 8, 9])
    ap.add_argument("--sources", nargs="+", default=["example-robot-data"],
                    help="catalogue sources (example-robot-data, composite, manifest, robot_descriptions)")
    ap.add_argument("--all-variants", action="store_true", help="keep entries that repeat another's geometry")
    return ap


def run(a) -> int:
    from ..robots import write_manifest

    entries = write_manifest(a.out, a.dofs, a.sources, distinct=not a.all_variants)
    by_dof = {d: sum(e.dof == d for e in entries) for d in sorted({e.dof for e in entries})}
    print(f"{a.out}: {len(entries)} arms (" + ", ".join(f"{n} with {d} DoF" for d, n in by_dof.items()) + ")")
    return 0


def main(argv: Optional[Sequence[str]] = None, prog: str = "morphik robots-manifest") -> int:
    return main_of(build_parser, run, argv, prog)

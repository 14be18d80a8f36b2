"""``nmes reproduce [STUDY ... | all] [--out DIR] [--jobs N] [--seed N]``.

Runs the dissertation's studies on virtual subjects and writes DIR/report.html (figures
embedded), DIR/report.md, DIR/reproduction.json and one folder per study with its
figures (PNG) and tables (CSV).
"""

from __future__ import annotations

import time
from pathlib import Path

from nmes.argtypes import int_range, nonneg_int


def _cmd(args) -> int:
    from nmes.experiments.studies.runner import reproduce, resolve
    from nmes.io.outputs import OutputClaim

    names = args.studies or ["all"]
    resolve(names)  # unknown names fail here, with the allowed ones listed
    stamp = time.strftime("%Y%m%d-%H%M%S")
    out = Path(args.out) if args.out else Path("runs") / f"reproduce-{stamp}"
    claim = OutputClaim(out, unique=not args.out)  # before any trial runs
    out = claim.out
    t0 = time.perf_counter()
    doc = reproduce(names, claim, jobs=args.jobs, progress=not args.quiet, seed=args.seed)
    wall = time.perf_counter() - t0
    n = sum(len(s["claims"]) for s in doc["studies"])
    held = sum(c["holds"] for s in doc["studies"] for c in s["claims"])
    print(f"{len(doc['studies'])} studies, {held} of {n} claims hold, {wall:.0f} s")
    for s in doc["studies"]:
        for c in s["claims"]:
            mark = "holds" if c["holds"] else "DOES NOT HOLD"
            print(f"  [{mark}] {s['name']}: {c['text']} ({c['source']})")
    print(f"report in {out}/report.html")
    return 0


def register(subparsers) -> None:
    s = subparsers.add_parser(
        "reproduce", help="reproduce the dissertation's tables and figures (ch. 3-6)",
        description="Run studies (names from 'nmes list', or 'all') and write a report.")
    s.add_argument("studies", nargs="*", metavar="STUDY", help="study names, or 'all' (default)")
    s.add_argument("--out", help="output directory (default runs/reproduce-<time>)")
    s.add_argument("--jobs", type=int_range(1, 64), default=1,
                   help="parallel processes (default 1)")
    s.add_argument("--seed", type=nonneg_int, default=0,
                   help="mixed into every trial's seeds: other subjects and noise "
                        "(default 0: the studies' own seeds)")
    s.add_argument("--quiet", action="store_true", help="no progress bars")
    s.set_defaults(func=_cmd)

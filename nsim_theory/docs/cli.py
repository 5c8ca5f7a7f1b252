"""``nsim docs``: build the documentation site, or refresh / check the generated pages in docs/."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..errors import NsimError

__all__ = ["register"]


def register(sub) -> None:
    p = sub.add_parser("docs", help="build the docs site from the code (MkDocs, strict), or refresh its pages",
                       description="Build the site into --out: docs/ plus freshly generated pages (home, derivation "
                                   "of SI §4, claims, 3D verdicts from docs/records, catalog, command-line and API "
                                   "reference), figures and the tutorials run, with warnings as errors. Run it from "
                                   "the repository root or pass --source. "
                                   "--update rewrites the generated pages committed under docs/; --check exits 1 "
                                   "if they are stale.")
    mode = p.add_mutually_exclusive_group(required=True)
    mode.add_argument("--out", type=Path, metavar="DIR", help="build the site here")
    mode.add_argument("--update", action="store_true", help="rewrite the generated pages under --source")
    mode.add_argument("--check", action="store_true", help="exit 1 if a generated page under --source is stale")
    p.add_argument("--source", type=Path, default=Path("docs"), help="the docs folder (default: docs)")
    p.add_argument("--series-order", default="5/2", help="highest power of sigma in the weak-series pages")
    p.add_argument("--no-figures", action="store_true",
                   help="skip the catalog figures and show the tutorials without running them (faster; --out only)")
    p.set_defaults(handler=_docs)


def _docs(args: argparse.Namespace) -> int:
    from ..cli import parse_order
    from .pages import generated_pages, stale_pages, write_pages
    order = parse_order(args.series_order, "--series-order")
    if args.no_figures and not args.out:
        raise NsimError("--no-figures applies to --out only")
    if not args.source.is_dir():
        raise NsimError(f"--source {args.source} is not a folder (run from the repository root)")
    pages = generated_pages(str(order), source=args.source)
    if args.update:
        written = write_pages(args.source, pages)
        print(f"wrote {len(written)} generated pages under {args.source}")
        return 0
    if args.check:
        stale = stale_pages(args.source, pages)
        for rel in stale:
            print(f"stale: {args.source / rel}")
        print(f"{len(stale)} of {len(pages)} generated pages stale" + (" (run nsim docs --update)" if stale else ""))
        return 1 if stale else 0
    from .site import build
    summary = build(args.out, source=args.source, pages=pages, figures=not args.no_figures)
    print(f"built {summary['out']}: {summary['pages']} generated pages, {summary['figures']} figures, tutorials "
          f"{'run' if summary['tutorials_run'] else 'not run'}, KaTeX from {summary['katex']}, strict", file=sys.stdout)
    return 0

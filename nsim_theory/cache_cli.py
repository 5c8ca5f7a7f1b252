"""``nsim cache info | clear``: list and clear the disk caches of every installed package."""

from __future__ import annotations

import math
import time

from .caches import cache_folders, clear, describe
from .cli import dump_json
from .errors import NsimError

__all__ = ["register"]


def register(sub) -> None:
    p = sub.add_parser("cache", help="list or clear the disk caches (symbolic results, scene references)",
                       description="The caches hold data only (JSON and npz, each entry checked before use), "
                                   "so a folder can be shared by a team: point NSIM_CACHE_DIR (symbolic) and "
                                   "NSIM_CACHE (scenes) at it. Entries of another library version are never "
                                   "read; `clear --stale` removes them.")
    acts = p.add_subparsers(dest="cache_command", metavar="ACTION")
    info = acts.add_parser("info", help="each cache's folder, entries and size, per kind")
    info.add_argument("--json", action="store_true", help="print the description as JSON")
    info.set_defaults(handler=_info)
    cl = acts.add_parser("clear", help="remove cache entries (all, older than N days, or the stale ones)",
                         description="Remove the entries of every cache (or --only NAME). Only the caches' "
                                     "own files are removed, never anything else in their folders.")
    cl.add_argument("--older-than", type=float, metavar="DAYS", help="only entries not written for DAYS days")
    cl.add_argument("--stale", action="store_true",
                    help="only entries no current code reads (other library versions, old pickles)")
    cl.add_argument("--only", action="append", metavar="NAME", help="only this cache (repeatable): see `info`")
    cl.add_argument("--dry-run", action="store_true", help="say what would be removed, remove nothing")
    cl.add_argument("--json", action="store_true", help="print what was removed as JSON")
    cl.set_defaults(handler=_clear)
    p.set_defaults(handler=lambda args: p.print_help() or 0)


def _size(nbytes: int) -> str:
    for unit in ("B", "kB", "MB", "GB"):
        if nbytes < 1000 or unit == "GB":
            return f"{nbytes:.0f} {unit}" if unit == "B" else f"{nbytes:.1f} {unit}"
        nbytes /= 1000
    return ""


def _age(seconds: float | None) -> str:
    if seconds is None:
        return "-"
    days = (time.time() - seconds) / 86400
    return f"{days:.1f} days ago" if days >= 1 else f"{days * 24:.1f} hours ago"


def _info(args) -> int:
    described = [describe(c) for c in cache_folders()]
    if args.json:
        dump_json(described)
        return 0
    for d in described:
        print(f"{d['name']}: {d['description']}")
        print(f"  folder   {d['folder'] or 'off'}")
        print(f"  entries  {d['entries']} ({_size(d['bytes'])}), {d['stale_entries']} stale; "
              f"newest {_age(d['newest'])}, oldest {_age(d['oldest'])}")
        for kind, k in d["kinds"].items():
            print(f"    {kind:40s} {k['entries']:6d}  {_size(k['bytes'])}")
    return 0


def _clear(args) -> int:
    if args.older_than is not None and not (math.isfinite(args.older_than) and args.older_than >= 0):
        raise NsimError(f"--older-than must be a number of days >= 0, got {args.older_than:g}")
    caches = cache_folders()
    names = [c.name for c in caches]
    for name in args.only or ():
        if name not in names:
            raise NsimError(f"unknown cache {name!r}; caches: {', '.join(names)}")
    chosen = [c for c in caches if not args.only or c.name in args.only]
    older = None if args.older_than is None else args.older_than * 86400
    done = [clear(c, older_than_s=older, stale_only=args.stale, dry_run=args.dry_run) for c in chosen]
    if args.json:
        dump_json(done)
        return 0
    verb = "would remove" if args.dry_run else "removed"
    for d in done:
        print(f"{d['name']}: {verb} {d['entries']} entries ({_size(d['bytes'])})")
    return 0

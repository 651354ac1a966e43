"""`python -m graspbench hands ...`: list, show and (re)build hand models."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("hands", help="hand models: list, show, build")
    hs = p.add_subparsers(dest="hands_command", metavar="SUBCOMMAND")
    ls = hs.add_parser("list", help="table of the hands in assets/hands/ (a broken folder: its error; exit 1)")
    ls.set_defaults(func=_list)
    sh = hs.add_parser("show", help="picture of a hand open, and closed around a 70 mm ball")
    sh.add_argument("name")
    sh.add_argument("--out", required=True, help="PNG file to write")
    sh.set_defaults(func=_show)
    bd = hs.add_parser("build", help="regenerate a built-in hand's MJCF from its builder (armar3_right)")
    bd.add_argument("name", choices=["armar3_right"])
    bd.set_defaults(func=_build)
    p.set_defaults(func=lambda args: (p.print_help(), 0)[1])


def _list(args) -> int:
    """One row per hand folder; a broken folder is a row with its error (exit status 1), never a crash."""
    from graspbench.hands.registry import hand_hash, scan_hands

    rows = [("name", "source", "joints", "actors", "preshapes", "protocol", "open", "hash")]
    broken = []
    for e in scan_hands():
        if not e.ok:
            rows.append((e.name, "BROKEN", "-", "-", "-", "-", "-", "-"))
            broken.append(e)
            continue
        h = e.spec
        try:
            digest = hand_hash(h)
        except Exception as exc:  # noqa: BLE001 - a file the model uses vanished since it loaded
            rows.append((e.name, "BROKEN", "-", "-", "-", "-", "-", "-"))
            broken.append(type(e)(e.name, e.folder, None, str(exc)))
            continue
        rows.append((h.name, h.source_file.name, str(len(h.joints)), str(len(h.actors)),
                     ", ".join(sorted(h.preshapes)) or "-", h.protocol, _open_text(h), digest))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    for k, r in enumerate(rows):
        print("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip())
        if k == 0:
            print("  ".join("-" * w for w in widths))
    for e in broken:
        print(f"\n{e.name}: {e.error}")
    return 1 if broken else 0


def _open_text(hand) -> str:
    """The open configuration: "0" when every actor joint opens at 0, else the joints that open at the
    limit nearest 0 (their range excludes 0), `name=value` (rad or m)."""
    off = [f"{j.name}={j.open:g}" for j in hand.joints if j.open != 0.0]
    return " ".join(off) if off else "0"


def _show(args) -> int:
    from graspbench.hands.show import hand_picture

    path, summary = hand_picture(args.name, args.out)
    print(summary)
    print(path)
    return 0


def _build(args) -> int:
    from graspbench.hands import armar3

    print(armar3.write())
    return 0

"""``jaxsim view RUN.npz``: play a run file in the browser (viser), or export it."""

from __future__ import annotations

from jaxsim.cli.options import port


def add_parser(sub) -> None:
    """Add ``jaxsim view`` and its flags to the subcommands ``sub``."""
    s = sub.add_parser("view", help="play a run file in the browser (viser), or export it")
    s.add_argument("run", metavar="RUN.npz", help="run file (or a .viser recording to play)")
    s.add_argument("--model", help="model overriding the run's model_xml")
    s.add_argument("--port", type=port, default=8080, help="HTTP port (8080)")
    s.add_argument("--export", metavar="FILE.viser", help="write a viser recording and exit")
    s.add_argument("--html", metavar="FILE.html", help="write an offline HTML player and exit")
    s.set_defaults(func=cmd_view)


def cmd_view(args) -> int:
    """``jaxsim view``: play the run file in the browser, or export it (``--export``,
    ``--html``)."""
    from jaxsim.viewer import view_command

    return view_command(args.run, model=args.model, port=args.port, export_path=args.export,
                        html_path=args.html)

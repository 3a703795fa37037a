"""The ``sitegen`` command line: ``build``, ``paper``, ``serve``, ``check``, ``measure``, ``new``.

Each verb is a thin wrapper: it loads the configuration (``--config``, default ``./sitegen.toml``),
applies the path overrides of this one run (``--catalog``, ``--results``, ``--site``, ``--paper``),
and calls one function. A domain error becomes one message on stderr (a line per problem: a
configuration or catalog with several mistakes names each) and exit status 2; nothing prints a
traceback at a user for bad input.
"""

from __future__ import annotations

import argparse
import errno
import sys
from pathlib import Path
from typing import Callable, Sequence

from . import __version__
from .config import Config, load_config
from .errors import ConfigError, SitegenError
from .stop import Terminated, checkpoint, stop_on_signals

__all__ = ["main", "make_parser", "Terminated"]

#: Exit status for "the tool could not do what was asked because of the input" (bad config, crop).
EXIT_INPUT = 2
#: Exit status after Ctrl-C (128 + SIGINT, as a shell reports it).
EXIT_INTERRUPTED = 130
#: Exit status after a SIGTERM (128 + SIGTERM), which stops a run as Ctrl-C does.
EXIT_TERMINATED = 143


#: The path overrides of one run: option, metavar, help.
_PATHS = {
    "catalog": ("FILE", "crop catalog CSV for this run (overrides [paths] catalog)"),
    "results": ("DIR", "results store for this run (overrides [paths] results)"),
    "site": ("DIR", "site output folder for this run (overrides [paths] site)"),
    "paper": ("DIR", "the paper's generated folder for this run (overrides [paths] paper)"),
}


def _common(parser: argparse.ArgumentParser, paths: Sequence[str] = tuple(_PATHS)) -> None:
    parser.add_argument("--config", type=Path, metavar="FILE",
                        help="configuration file (default: ./sitegen.toml, or built-in defaults)")
    for name in paths:
        metavar, text = _PATHS[name]
        parser.add_argument(f"--{name}", type=Path, metavar=metavar, help=text)


def make_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="sitegen",
        description=(
            "Analyse CellMap segmentation crops (membrane curvature, protrusion and contact gap) "
            "and render, from one results store, the web companion and the manuscript's numbers."
        ),
    )
    parser.add_argument("--version", action="version", version=f"sitegen {__version__}")
    verbs = parser.add_subparsers(dest="verb", metavar="VERB", required=True)

    build = verbs.add_parser(
        "build", help="analyse stale crops, aggregate, render the site and the paper",
        description="Analyse every crop whose results are stale, aggregate the tables, and render "
                    "the site and the paper's generated files from the results store.",
    )
    _common(build)
    build.add_argument("--render-only", action="store_true",
                       help="do not analyse: recompute the tables and render from the existing store")
    build.add_argument("--crop", action="append", metavar="CROP", dest="crops",
                       help="analyse only this crop (repeatable)")
    build.add_argument("--workers", type=_positive_int, default=1, metavar="N",
                       help="analyse crops in N local processes (default 1)")
    build.add_argument("--scheduler", metavar="ADDRESS",
                       help="analyse crops on the Dask cluster whose scheduler is at ADDRESS "
                            "(e.g. tcp://10.0.0.5:8786); the store is written locally")
    build.add_argument("--force", action="store_true",
                       help="re-analyse every crop (every --crop, if given), fresh or not")
    build.add_argument("--strict", action="store_true",
                       help="exit 1 when the build warned (after writing everything, as without "
                            "it), e.g. to keep a site with warnings from being published")

    paper = verbs.add_parser(
        "paper", help="write LaTeX tables and number macros from the results store",
        description="Write the paper's generated folder ([paths] paper, default "
                    "paper/generated/: LaTeX tables and number macros) from the store. A store "
                    "of per-crop rows alone gets its aggregate tables computed first.",
    )
    _common(paper, paths=("results", "paper"))
    paper.add_argument("--pdf", action="store_true", help="also compile the methods section with latexmk")
    paper.add_argument("--strict", action="store_true",
                       help="exit 1 when writing the files, or with --pdf TeX, warned (an "
                            "overfull line, a missing glyph), after writing everything")

    serve = verbs.add_parser(
        "serve", help="build, serve the site on 127.0.0.1 and rebuild on change",
        description="Build the site, serve it on 127.0.0.1, and rebuild the site and the paper's "
                    "files when the content, templates, catalog, results or sitegen.toml "
                    "change (a [paths] edit is reported: start serve again to apply it); open "
                    "pages reload themselves after a rebuild, and show the error of one that "
                    "failed. Ctrl-C stops it (exit 0).",
    )
    _common(serve)
    serve.add_argument("--port", type=int, default=8000, help="port on 127.0.0.1 (default 8000)")
    serve.add_argument("--render-only", action="store_true",
                       help="do not analyse stale crops first: serve the store as it is (e.g. the "
                            "study's imported store, whose crops are in the bucket)")
    serve.add_argument("--workers", type=_positive_int, default=1, metavar="N",
                       help="analyse stale crops in N local processes before serving (default 1)")
    serve.add_argument("--strict", action="store_true",
                       help="show a build's warnings over every open page until a rebuild "
                            "warns no more (what `build --strict` would fail on)")

    check = verbs.add_parser(
        "check", help="fail when the site or the paper is stale or disagrees with the store",
        description="Exit 1, with a list, when the site or the paper's generated folder is older "
                    "than the "
                    "store, when a number differs between them, when one of their files is not as "
                    "sitegen wrote it, or when the store's manifest does not match the catalog and "
                    "parameters.",
    )
    _common(check)

    measure = verbs.add_parser(
        "measure", help="measure the pipeline's own figures (noise floor, bias, smoothing scale, "
                        "the suite's floors)",
        description="Measure the figures the Methods page quotes of the method itself (the noise "
                    "floor of |H| on a flat membrane, the bias on a thin cylinder, the effective "
                    "scale of the protrusion smoothing, and the wider suite's floors: a flat "
                    "membrane's roughness and flat share, a sinusoid's roughness against its "
                    "prediction, a ball's voxel-face area) on phantoms, at the configured "
                    "parameters, and keep them in the store's manifest. No crop is read. `build` "
                    "does this itself; run it for a store that is only ever rendered "
                    "(--render-only), such as an imported one.",
    )
    _common(measure, paths=("results",))

    new = verbs.add_parser(
        "new", help="start a project: a sitegen.toml and a catalog of two phantom crops",
        description="Write sitegen.toml and crops.csv into FOLDER (default: this folder), a "
                    "project that builds at once: its catalog holds two phantom crops, one per "
                    "preparation, which stand in for yours until you replace their rows. "
                    "Nothing is overwritten.",
    )
    new.add_argument("folder", nargs="?", type=Path, default=Path("."), metavar="FOLDER",
                     help="the project's folder (created if missing; default: this folder)")
    return parser


def _config(args: argparse.Namespace) -> Config:
    if args.config is None and not Path("sitegen.toml").is_file():
        # Run from the wrong folder, every path would silently point somewhere else.
        print(f"sitegen {args.verb}: no sitegen.toml in {Path.cwd()}: using the built-in "
              "defaults, with paths relative to this folder (--config FILE names another)",
              file=sys.stderr)
    config = load_config(args.config)
    return config.with_paths(**{name: getattr(args, name, None) for name in _PATHS})


def _paper(config: Config, *, pdf: bool) -> int:
    from .render.latexmk import compile_pdf
    from .render.paper import render_paper
    from .store import Store

    problem = config.paths_problem() or config.paper_problem()
    if problem is not None:
        raise ConfigError(problem)
    if pdf and config.paper.macro_prefix:
        # The methods section quotes the unprefixed names: a prefixed set has nothing to compile.
        raise ConfigError(f"--pdf compiles the methods section, which quotes the unprefixed "
                          f"macros; this configuration's [paper] macro_prefix "
                          f"{config.paper.macro_prefix!r} makes a set of numbers to \\input beside "
                          "an unprefixed one (compile that one's methods instead)")
    out = config.path("paper")
    store = Store(config.path("results"))
    from .build import no_rows_problem

    problem = no_rows_problem(store, f"the paper in {out}")
    if problem is not None:
        raise SitegenError(problem)
    _aggregate_if_missing(store)
    written = render_paper(config, store, out)
    print(f"sitegen paper: wrote {len(written)} files to {out}", file=sys.stderr)
    if pdf:
        from .console import log
        from .render.latexmk import compiled_warnings

        compiled = compile_pdf(out)
        # What TeX warns of on the page (a table into the margin, a glyph the font lacks) is
        # said, not only left in the log; ``--strict`` fails on it.
        for warning in compiled_warnings(compiled):
            log(f"warning: paper: LaTeX: {warning}")
        print(f"sitegen paper: compiled {compiled}", file=sys.stderr)
    return 0


def _aggregate_if_missing(store) -> None:
    """Compute the aggregate tables of a store that has per-crop rows but no tables yet.

    A fresh clone's study store holds the per-crop table without its tables (they are computed,
    not published), so ``sitegen paper`` would otherwise send the user to ``build --render-only``
    for three seconds of statistics. This is no analysis: the tables come from the rows alone,
    exactly as a render-only build computes them. Tables that exist but are older than the rows
    are left for :func:`~sitegen.render.paper.render_paper` to refuse: the site was rendered
    from them, and recomputing them here would leave the site and the paper disagreeing.
    """
    from .build import aggregate
    from .console import log

    if not store.has_per_crop() or store.list_tables():
        # No rows: the analysis has to run first. Some tables but not all: a damaged store,
        # which render_paper names table by table.
        return
    log(f"sitegen paper: {store.root} has per-crop rows but no aggregate tables yet: computing "
        "them first, as `sitegen build --render-only` does")
    aggregate(store)


def _command() -> str:
    """How the user can call sitegen again, as this run was called: ``sitegen`` where that is
    the one on PATH, the console script's own path where it is not (the quick start installs
    into .venv/bin, not on PATH), or ``python -m sitegen``."""
    import shlex
    import shutil

    called = Path(sys.argv[0]) if sys.argv and sys.argv[0] else None
    if called is not None and called.name == "__main__.py" and called.parent.name == "sitegen":
        return f"{shlex.quote(sys.executable)} -m sitegen"
    if called is None or called.name != "sitegen":
        return "sitegen"   # called from Python (a test, a script): the documented name
    on_path = shutil.which("sitegen")
    if on_path and Path(on_path).resolve() == called.resolve():
        return "sitegen"
    return shlex.quote(str(called.absolute()))


def _new(folder: Path) -> int:
    import shlex

    from .scaffold import new_project

    written = new_project(folder)
    where = folder.expanduser().resolve()   # where new_project wrote: '~/study' is in $HOME
    print(f"sitegen new: wrote {' and '.join(str(p) for p in written)}", file=sys.stderr)
    go = "" if where == Path.cwd().resolve() else f"cd {shlex.quote(str(where))} && "
    command = _command()
    print(f"sitegen new: next, `{go}{command} build` analyses the two phantom crops of crops.csv, "
          "which stand in for yours: replace their rows with your crops (README, \"Catalogs\"), "
          f"and `{command} serve` shows the site as you edit", file=sys.stderr)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = make_parser()
    args, extra = parser.parse_known_args(argv)
    if extra:
        # An option the verb does not take is the verb's error, with the verb's own usage line
        # (argparse would report it with the top-level one, which lists no option).
        verbs = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        verbs.choices[args.verb].error(f"unrecognized arguments: {' '.join(extra)}")
    with stop_on_signals():
        status = _run(args)
        # (serve ends at Ctrl-C by design, with its own line and status 0.)
        if status in (EXIT_INTERRUPTED, EXIT_TERMINATED) or args.verb == "serve":
            return status
        try:
            # A library caught the interruption and the verb ran on: its status still says
            # that it was stopped (sitegen.stop).
            checkpoint()
        except KeyboardInterrupt as exc:
            return _interrupted(args, exc)
        return status


def _run(args: argparse.Namespace) -> int:
    try:
        if args.verb == "new":
            return _new(args.folder)
        config = _config(args)
        if args.verb == "build":
            from .build import build

            if args.render_only and (args.crops or args.force or args.workers != 1
                                     or args.scheduler):
                raise ConfigError("--render-only analyses no crop, so --crop, --force, "
                                  "--workers and --scheduler would do nothing; leave them out, "
                                  "or leave out --render-only")
            if args.scheduler and args.workers != 1:
                raise ConfigError("choose either --workers (local processes) or --scheduler "
                                  "(a Dask cluster), not both")

            return _strictly(args, lambda: build(
                config, render_only=args.render_only, crops=args.crops, workers=args.workers,
                force=args.force, scheduler=args.scheduler))
        if args.verb == "paper":
            return _strictly(args, lambda: _paper(config, pdf=args.pdf))
        if args.verb == "serve":
            from .build import build
            from .render.serve import once_the_store_is_free, serve

            # The port first: a busy or impossible one must not wait for a whole build.
            _check_port(args.port)
            # Bring the store up to date first (only stale crops are analysed, none with
            # --render-only); serve then renders the site for the address it serves it at, and
            # after that a change of content, templates or results re-renders it from the store.
            if args.render_only and args.workers != 1:
                raise ConfigError("--render-only analyses no crop, so --workers would do "
                                  "nothing; leave one of them out")
            # A build already writing the store brings it up to date itself: serve waits for
            # it, where a second `sitegen build` is refused.
            def bring_up_to_date(cfg) -> None:
                build(cfg, render_only=args.render_only, workers=args.workers,
                      render_outputs=False)

            # An edit of sitegen.toml is applied as it is saved, also one saved while the store
            # is brought up to date: the file as it was read is remembered now, and read again
            # from the same path with this command line's overrides.
            from .render.serve import snapshot

            seen = snapshot([Path(config.source)]) if config.source else None
            from .console import python_warnings_logged, warnings_logged

            # Its warnings are the first build's, under --strict.
            warned_from = warnings_logged()
            with python_warnings_logged():
                once_the_store_is_free(lambda: bring_up_to_date(config),
                                       then="brings the store up to date and builds the site")
            # (An edit saved during that build is seen by serve's first build, which renders.)
            return serve(config, args.port, prepare=bring_up_to_date, config_seen=seen,
                         reload=lambda: load_config(config.source).with_paths(
                             **{name: getattr(args, name, None) for name in _PATHS}),
                         strict=args.strict, warned_from=warned_from)
        if args.verb == "measure":
            from .build import measure

            return measure(config)
        if args.verb == "check":
            from .check import run_check

            # The note closes a failed check, unless a line of it already gave that advice.
            return run_check(config, note=_no_config_hint(args))
    except SitegenError as exc:
        hint = _no_config_hint(args)
        print(f"sitegen {args.verb}: error: {exc}" + (f" ({hint})" if hint else ""),
              file=sys.stderr)
        return EXIT_INPUT
    except OSError as exc:
        # The file system refused (a --results that is a file, a full disk, no permission):
        # one line naming the path, the folder it belongs to and what to do, not a traceback.
        print(f"sitegen {args.verb}: error: "
              f"{os_error_text(exc, locals().get('config'), args)}", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt as exc:
        return _interrupted(args, exc)
    raise AssertionError(f"unhandled verb {args.verb!r}")  # argparse restricts the choices


def _interrupted(args: argparse.Namespace, exc: KeyboardInterrupt) -> int:
    """Say that the verb was stopped, and return its exit status. Every write is atomic and
    each crop is recorded whole: what finished is kept, and the next run takes up the rest."""
    kept = (" (crops already analysed are in the store)"
            if args.verb in ("build", "serve") and not args.render_only else "")
    how = "terminated (SIGTERM)" if isinstance(exc, Terminated) else "interrupted"
    print(f"sitegen {args.verb}: {how}; what was finished is kept{kept}, and the next "
          "run goes on from there", file=sys.stderr)
    return EXIT_TERMINATED if isinstance(exc, Terminated) else EXIT_INTERRUPTED


#: What an errno means to someone who has to fix it (the rest: the system's own words).
_OS_REASONS = {
    errno.EROFS: ("the file system is read-only", "make it writable"),
    errno.EACCES: ("permission denied", "make it writable for this user"),
    errno.EPERM: ("not permitted", "make it writable for this user"),
    errno.ENOSPC: ("no space left on the device", "free some space"),
    errno.EDQUOT: ("the disk quota is used up", "free some space"),
    errno.ENOENT: ("no such file or folder", "check the path"),
    errno.ENOTDIR: ("a part of the path is a file, not a folder", "check the path"),
    errno.EISDIR: ("it is a folder, not a file", "check the path"),
    errno.EEXIST: ("a file is there, where a folder is needed", "move it, or check the path"),
}

#: The configured folders, by how a message names them.
_OS_ROLES = (("results", "the results store"), ("site", "the site folder"),
             ("paper", "the paper folder"), ("phantom_cache", "the phantom cache"),
             ("render_cache", "the render cache"), ("catalog", "the catalog"))


def os_error_text(exc: OSError, config: Config | None, args: argparse.Namespace) -> str:
    """One line for a refusal of the file system: the path, which of the project's folders it
    is in (the results store, the site folder, ...), why in plain words, and what to do."""
    if not exc.filename:
        return str(exc)
    reason, todo = _OS_REASONS.get(exc.errno, (exc.strerror or str(exc), ""))
    path = Path(exc.filename).resolve()   # as config.path resolves the folders
    text, where = f"{path}: {reason}", None
    for name, what in (_OS_ROLES if config is not None else ()):
        folder, set_by = config.path(name), config.set_by(name)
        if path == folder:
            text, where = f"{what} {path}: {reason}", set_by
            break
        if folder in path.parents:
            text, where = f"{path}, in {what} {folder}: {reason}", set_by
            break
        if path in folder.parents:
            text, where = f"{path}, on the way to {what} {folder}: {reason}", set_by
            break
    else:
        if args.verb == "new":
            text = f"the new project's folder {path}: {reason}"
    if todo:
        text += f"; {todo}" + (f", or choose another with {where}" if where else "")
    return text


def _strictly(args: argparse.Namespace, run: Callable[[], int]) -> int:
    """``run``'s exit status, or with ``--strict`` 1 where it warned (the log's warning lines,
    Python's warnings among them): its outputs are written all the
    same, and only the status says it."""
    from .console import python_warnings_logged, warnings_logged

    before = warnings_logged()
    with python_warnings_logged():
        status = run()
    warned = warnings_logged() - before
    if args.strict and warned:
        what = {"build": "the build", "paper": "writing the paper"}[args.verb]
        print(f"sitegen {args.verb}: --strict: besides the crop(s) that failed, {what} "
              f"warned {warned} time(s) (above)" if status else
              f"sitegen {args.verb}: --strict: {what} warned {warned} time(s) (above), so "
              "it fails; its outputs are written as without --strict", file=sys.stderr)
        return status or 1
    return status


def _no_config_hint(args: argparse.Namespace) -> str:
    """Where a verb that found no sitegen.toml fails, what is most often wrong: the folder (a
    store or catalog 'missing' under the defaults is one of another folder)."""
    if args.verb == "new" or args.config is not None or Path("sitegen.toml").is_file():
        return ""
    return (f"no sitegen.toml in {Path.cwd()}, so this ran on the built-in defaults: run "
            "sitegen in the project's folder, or name its file with --config")


def _check_port(port: int) -> None:
    import socket

    from .render.serve import HOST

    if not 0 <= port <= 65535:
        raise SitegenError(f"--port {port}: a port lies in 0..65535")
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind((HOST, port))
        except OSError as exc:
            raise SitegenError(f"--port {port}: cannot serve on {HOST}:{port} ({exc.strerror}); "
                               "choose another port") from None


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be 1 or more, got {value}")
    return value


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

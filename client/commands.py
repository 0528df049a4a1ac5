"""The client subcommands of ``artgrid``: observe, learn, recognize, demonstrate, categories, cells, create-cell,
delete-cell, export and import.

Each is ``NAME(argv) -> int`` as ``client.cli`` expects. Output is a rich table or tree for people and JSON
(``--json``) for scripts; a failure prints one line on stderr and returns a code of :class:`schemas.cli.Exit`
(1 refused or unusable input, 2 usage, 3 unreachable), never a traceback. The cell is always ``--cell NAME``
(``create-cell`` and ``delete-cell`` also take it as their one positional argument).

Files given to ``observe``/``learn``/``recognize`` are PNG or JPEG images, or JSON: a list of objects
(``[{"type": "cube", "x": 90, "y": 100, "rotation": 0}, ...]``) or an Observation-shaped object
(``{"objects": [...], "sequence": [...], "cell": ..., "mode": ...}``). Every file is read and checked before
the first one is sent (its JSON, its objects, its cell name, and each object type against the service's catalog,
fetched once), so a typo in the tenth file does not leave nine learned; a refused batch sends nothing.
``--cell``/``--mode`` given on the command line win over the file's own ``cell``/``mode``; the command
``learn``/``recognize`` fixes the mode.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ValidationError
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table
from rich.tree import Tree

from client._base import read_token_file
from client._exceptions import ARTgridError, Conflict, ConnectionFailed, InvalidInput, ServerError
from client._inputs import FrameLike, ObjectLike, check_cell, coerce_objects, image_type
from client._sync import ARTgridClient
from schemas import (
    CameraInfo,
    CategoryInfo,
    CategoryTree,
    CellConfig,
    CellInfo,
    Demonstration,
    Frame,
    Mode,
    Observation,
    ObserveReply,
)
from schemas.cli import DEFAULT_CELL, CommandError, Exit, add_cell, cell_of, doc, parser, run
from schemas.files import write_atomically

__all__ = [
    "categories",
    "cells",
    "create_cell",
    "delete_cell",
    "demonstrate",
    "export",
    "import_",
    "learn",
    "observe",
    "recognize",
]

EXIT_OK, EXIT_ERROR, EXIT_USAGE, EXIT_UNREACHABLE = Exit.OK, Exit.FAILED, Exit.USAGE, Exit.UNREACHABLE
_IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg"}


class _FileError(CommandError):
    """An input file that cannot be used; the message names the file."""


# -- shared plumbing -------------------------------------------------------------------------------------------


def _parser(name: str, description: str) -> argparse.ArgumentParser:
    p = parser(f"artgrid {name}", description)
    conn = p.add_argument_group("connection")
    conn.add_argument("--url", help=doc("service URL", env="ARTGRID_URL", default="http://127.0.0.1:8000"))
    conn.add_argument("--token", help=doc("bearer token", env="ARTGRID_API_TOKEN", default="none"))
    conn.add_argument(
        "--token-file", type=Path, help=doc("file whose first line is the bearer token", env="ARTGRID_TOKEN_FILE")
    )
    conn.add_argument("--timeout", type=float, default=30.0, help=doc("seconds per request"))
    p.add_argument("--json", action="store_true", help=doc("print JSON for scripts instead of tables"))
    return p


def _cell(args: argparse.Namespace, *fallbacks: str | None) -> str:
    """The cell: ``--cell``, else the first of ``fallbacks`` given, else ``$ARTGRID_CELL``, else ``default``."""
    for name in (args.cell, *fallbacks):
        if name:
            return str(name)
    return os.environ.get("ARTGRID_CELL") or DEFAULT_CELL


def _client(args: argparse.Namespace) -> ARTgridClient:
    token = args.token
    if token is None and args.token_file is not None:
        token = read_token_file(args.token_file)
    return ARTgridClient(args.url, token=token, timeout=args.timeout)


def _stdout() -> Console:
    # A pipe gets a wide fixed width so tables are not folded at rich's 80-column default.
    return Console(width=None if sys.stdout.isatty() else 160, highlight=False)


def _error_line(exc: ARTgridError) -> str:
    if isinstance(exc, ServerError) and exc.status:
        return f"{exc.message} ({exc.error}, HTTP {exc.status})"
    return exc.message


def _run(name: str, p: argparse.ArgumentParser, argv: list[str], body: Callable[[argparse.Namespace], int]) -> int:
    def main() -> int:
        args = p.parse_args(argv)
        try:
            return body(args)
        except ConnectionFailed as exc:
            raise CommandError(exc.message, Exit.UNREACHABLE) from None
        except ARTgridError as exc:
            raise CommandError(_error_line(exc)) from None

    return run(f"artgrid {name}", main)


def _print_json(value: Any) -> None:
    sys.stdout.write(json.dumps(value, indent=2) + "\n")
    sys.stdout.flush()


def _dump(model: BaseModel) -> Any:
    return model.model_dump(mode="json")


@contextmanager
def _progress(total: int, enabled: bool, what: str) -> Iterator[Callable[[str], None]]:
    """A progress bar on stderr while files are sent; yields ``advance(label)``."""
    if not enabled:
        yield lambda label: None
        return
    bar = Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TextColumn("{task.fields[label]}"),
        console=Console(stderr=True),
        transient=True,
    )
    with bar:
        task = bar.add_task(what, total=total, label="")

        def advance(label: str) -> None:
            bar.update(task, advance=1, label=label)

        yield advance


# -- reading input files ---------------------------------------------------------------------------------------


def _is_image_file(path: Path) -> bool:
    if path.suffix.lower() in _IMAGE_SUFFIXES:
        return True
    try:
        with path.open("rb") as f:
            head = f.read(8)
    except OSError:
        return False
    try:
        image_type(head)
    except InvalidInput:
        return False
    return True


def _check_image(path: Path) -> None:
    try:
        with path.open("rb") as f:
            head = f.read(8)
    except OSError as exc:
        raise _FileError(f"{path}: {exc.strerror or exc}") from None
    try:
        image_type(head)
    except InvalidInput:
        raise _FileError(f"{path}: not a PNG or JPEG image") from None


def _read_json(path: Path) -> Any:
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise _FileError(f"{path}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise _FileError(f"{path}: neither an image nor UTF-8 JSON") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise _FileError(f"{path}: invalid JSON: {exc.msg} (line {exc.lineno})") from None


def _mode(text: str) -> Mode:
    if text == "learn":
        return "learn"
    if text == "recognize":
        return "recognize"
    raise _FileError(f"mode must be learn or recognize, got {text!r}")


def _validation_message(exc: ValidationError) -> str:
    first = exc.errors()[0]
    loc = ".".join(str(p) for p in first["loc"])
    return f"{loc + ': ' if loc else ''}{first['msg']}"


@dataclass
class _Input:
    """One observation read from a file, ready to send."""

    path: Path
    objects: list[ObjectLike] | None = None
    image: bytes | Path | None = None
    sequence: list[int] | None = None
    cell: str | None = None
    mode: str | None = None


def _load_observation(path: Path) -> _Input:
    if _is_image_file(path):
        _check_image(path)
        return _Input(path, image=path)
    value = _read_json(path)
    if isinstance(value, list):
        return _Input(path, objects=value)
    if isinstance(value, dict):
        try:
            obs = Observation.model_validate(value)
        except ValidationError as exc:
            raise _FileError(f"{path}: {_validation_message(exc)}") from None
        return _Input(
            path,
            objects=list(obs.objects) if obs.objects is not None else None,
            image=obs.image.data if obs.image is not None else None,
            sequence=obs.sequence,
            cell=value.get("cell"),
            mode=value.get("mode"),
        )
    raise _FileError(f"{path}: expected a list of objects or an observation object")


def _load_frames(paths: Sequence[Path]) -> tuple[list[FrameLike], str | None, str | None]:
    """Frames from files; one JSON file holding a whole Demonstration gives all of them (and its cell/mode)."""
    if len(paths) == 1 and not _is_image_file(paths[0]):
        value = _read_json(paths[0])
        if isinstance(value, dict) and "frames" in value:
            try:
                demo = Demonstration.model_validate(value)
            except ValidationError as exc:
                raise _FileError(f"{paths[0]}: {_validation_message(exc)}") from None
            return list(demo.frames), value.get("cell"), value.get("mode")
    frames: list[FrameLike] = []
    for path in paths:
        if _is_image_file(path):
            _check_image(path)
            frames.append(path)
            continue
        value = _read_json(path)
        if isinstance(value, list):
            frames.append(value)
        elif isinstance(value, dict):
            try:
                frames.append(Frame.model_validate(value))
            except ValidationError as exc:
                raise _FileError(f"{path}: {_validation_message(exc)}") from None
        else:
            raise _FileError(f"{path}: expected a list of objects or a frame object")
    return frames, None, None


def _frame_objects(frame: FrameLike) -> Sequence[ObjectLike] | None:
    if isinstance(frame, Frame):
        return frame.objects
    if isinstance(frame, list):
        return frame
    return None


def _check_batch(art: ARTgridClient, entries: Sequence[tuple[str, Sequence[ObjectLike] | None, str]]) -> None:
    """Check every input of a batch before the first is sent: its cell name, its objects, and each object's type
    against the service's catalog (fetched once). Images were checked to be PNG or JPEG when read; what they show
    is known only once the service detects it."""
    types: dict[str, int] | None = None
    for label, objects, cell in entries:
        try:
            check_cell(cell)
            poses = coerce_objects(objects) if objects is not None else []
        except InvalidInput as exc:
            raise _FileError(f"{label}: {exc.message}; nothing was sent") from None
        for j, pose in enumerate(poses):
            if types is None:
                types = art.object_types()
            ref = pose.type
            if (ref not in types.values()) if isinstance(ref, int) else (ref not in types):
                known = ", ".join(f"{name} ({tid})" for name, tid in types.items())
                raise _FileError(f"{label}: objects[{j}]: unknown object type {ref!r} (the service knows {known}); "
                                 "nothing was sent")


# -- rendering replies -----------------------------------------------------------------------------------------


def _level(outcome: Any) -> str:
    if outcome.category is None:
        return "-"
    return f"{outcome.category} (new)" if outcome.created else str(outcome.category)


def _score(outcome: Any) -> str:
    if outcome.created:
        return "-"  # a new category copies the input; its score says nothing
    mark = "pass" if outcome.passed else "fail"
    return f"{outcome.score:.3f} {mark} / {outcome.vigilance:.2f}"


def _result(reply: ObserveReply) -> str:
    if reply.mode == "recognize":
        return "recognized" if reply.recognized else "not recognized"
    if reply.ga1.created:
        return "new Ga1 + Ga2"
    if reply.ga2.created:
        return "new Ga2"
    return "learned (resonance)"


def _replies_table(replies: Sequence[tuple[str, ObserveReply]]) -> Table:
    table = Table()
    for column in ("input", "mode", "Ga1", "Ga1 score", "Ga2", "Ga2 score", "result", "objects", "steps"):
        table.add_column(column, justify="right" if column in ("objects", "steps") else "left")
    for label, r in replies:
        table.add_row(
            label,
            r.mode,
            _level(r.ga1),
            _score(r.ga1),
            _level(r.ga2),
            _score(r.ga2),
            _result(r),
            str(len(r.objects)),
            str(len(r.assembly_sequence)),
        )
    return table


def _sequence_table(reply: ObserveReply) -> Table:
    table = Table(title=f"assembly sequence of Ga2 {reply.ga2.category}", title_justify="left")
    for column in ("step", "type", "x", "y", "rotation", "x obs", "y obs"):
        table.add_column(column, justify="right")
    for s in reply.assembly_sequence:
        table.add_row(
            str(s.step),
            str(s.type),
            f"{s.x:.1f}",
            f"{s.y:.1f}",
            f"{s.rotation:.1f}",
            f"{s.x_obs:.1f}",
            f"{s.y_obs:.1f}",
        )
    return table


def _cells_table(infos: Sequence[CellInfo]) -> Table:
    table = Table()
    for column in ("cell", "Ga1", "Ga2", "observations", "owner"):
        table.add_column(column, justify="left" if column in ("cell", "owner") else "right")
    for c in infos:
        table.add_row(c.name, str(c.ga1_categories), str(c.ga2_categories), str(c.observations), c.owner or "")
    return table


def _category_row(c: CategoryInfo) -> list[str]:
    return [
        str(c.id),
        f"Ga{c.level}",
        "" if c.parent is None else str(c.parent),
        str(c.count),
        str(len(c.mto)),
        str(len(c.assembly_sequence)) if c.level == 2 else "",
        ", ".join(str(x) for x in c.children),
    ]


def _categories_table(tree: CategoryTree) -> Table:
    table = Table()
    for column in ("id", "level", "parent", "count", "objects", "steps", "children"):
        table.add_column(column, justify="left" if column in ("level", "children") else "right")
    for node in tree.tree:
        table.add_row(*_category_row(node.category))
        for child in node.children:
            table.add_row(*_category_row(child))
    return table


def _heading(replies: Sequence[tuple[str, ObserveReply]]) -> str:
    # A line of its own rather than a table title, which rich would fold to the table's width.
    return "cell " + ", ".join(sorted({r.cell for _, r in replies}))


def _tree_heading(tree: CategoryTree) -> str:
    return f"cell {tree.cell}: {tree.ga1_count} Ga1, {tree.ga2_count} Ga2 categories"


def _describe(c: CategoryInfo) -> str:
    text = f"Ga{c.level} [bold]{c.id}[/bold]  count {c.count}, {len(c.mto)} objects"
    if c.level == 2 and c.assembly_sequence:
        text += f", sequence of {len(c.assembly_sequence)} steps"
    return text


def _categories_tree(tree: CategoryTree) -> Tree:
    root = Tree(_tree_heading(tree))
    for node in tree.tree:
        branch = root.add(_describe(node.category))
        for child in node.children:
            branch.add(_describe(child))
    return root


# -- observe / learn / recognize -------------------------------------------------------------------------------


def _observe_parser(name: str, description: str, with_mode: bool) -> argparse.ArgumentParser:
    p = _parser(name, description)
    p.add_argument("files", nargs="+", type=Path, metavar="FILE", help="PNG/JPEG image or JSON object list")
    p.add_argument(
        "--cell", metavar="NAME",
        help=doc("cell name", env="ARTGRID_CELL", default=f"the file's own, else {DEFAULT_CELL}"),
    )
    if with_mode:
        p.add_argument("--mode", choices=("learn", "recognize"), help=doc("mode", default="the file's own, else learn"))
    return p


def _send_observations(args: argparse.Namespace, fixed_mode: str | None) -> int:
    try:
        inputs = [_load_observation(path) for path in args.files]
    except _FileError as exc:
        raise _FileError(f"{exc.message}; nothing was sent") from None
    done: list[tuple[str, ObserveReply]] = []
    failure: ARTgridError | None = None
    modes = [_mode(fixed_mode or getattr(args, "mode", None) or item.mode or "learn") for item in inputs]
    cells = [_cell(args, item.cell) for item in inputs]
    with _client(args) as art:
        _check_batch(art, [(str(i.path), i.objects, c) for i, c in zip(inputs, cells, strict=True)])
        with _progress(len(inputs), len(inputs) > 1 and not args.json, "sending") as advance:
            for item, mode, cell in zip(inputs, modes, cells, strict=True):
                try:
                    reply = art.observe(item.objects, image=item.image, cell=cell, mode=mode, sequence=item.sequence)
                except ARTgridError as exc:
                    exc.message = f"{item.path}: {exc.message}"
                    failure = exc
                    break
                done.append((str(item.path), reply))
                advance(item.path.name)
    if args.json:
        _print_json([_dump(r) for _, r in done])
    elif done:
        console = _stdout()
        console.print(_heading(done))
        console.print(_replies_table(done))
        if len(done) == 1 and done[0][1].assembly_sequence:
            console.print(_sequence_table(done[0][1]))
    if failure is not None:
        raise failure
    return EXIT_OK


def observe(argv: list[str]) -> int:
    """``artgrid observe FILE... [--mode learn|recognize] [--cell C]``: send scenes, print each reply."""
    p = _observe_parser("observe", "Send images or JSON object lists to the ARTgrid service.", with_mode=True)
    return _run("observe", p, argv, lambda a: _send_observations(a, None))


def learn(argv: list[str]) -> int:
    """``artgrid learn FILE... [--cell C]``: learn from each scene in turn (each file is one learning event)."""
    p = _observe_parser("learn", "Send observations in learn mode.", with_mode=False)
    return _run("learn", p, argv, lambda a: _send_observations(a, "learn"))


def recognize(argv: list[str]) -> int:
    """``artgrid recognize FILE... [--cell C]``: classify each scene; memory is unchanged."""
    p = _observe_parser("recognize", "Send observations in recognize mode (memory unchanged).", with_mode=False)
    return _run("recognize", p, argv, lambda a: _send_observations(a, "recognize"))


def demonstrate(argv: list[str]) -> int:
    """``artgrid demonstrate FRAME... [--cell C] [--mode M]``: send an ordered series of frames as one demonstration."""
    p = _parser("demonstrate", "Send an assembly shown frame by frame; the order objects appear in is learned.")
    p.add_argument("frames", nargs="+", type=Path, metavar="FRAME", help="image or JSON object list, in order")
    p.add_argument(
        "--cell", metavar="NAME",
        help=doc("cell name", env="ARTGRID_CELL", default=f"the file's own, else {DEFAULT_CELL}"),
    )
    p.add_argument("--mode", choices=("learn", "recognize"), help=doc("mode", default="the file's own, else learn"))

    def body(args: argparse.Namespace) -> int:
        try:
            frames, file_cell, file_mode = _load_frames(args.frames)
        except _FileError as exc:
            raise _FileError(f"{exc.message}; nothing was sent") from None
        cell = _cell(args, file_cell)
        mode = _mode(args.mode or file_mode or "learn")
        with _client(args) as art:
            _check_batch(art, [(f"frame {i + 1}", _frame_objects(f), cell) for i, f in enumerate(frames)])
            reply = art.demonstrate(frames, cell=cell, mode=mode)
        if args.json:
            _print_json(_dump(reply))
            return EXIT_OK
        console = _stdout()
        console.print(_heading([("", reply)]))
        console.print(_replies_table([(f"{len(frames)} frames", reply)]))
        if reply.assembly_sequence:
            console.print(_sequence_table(reply))
        return EXIT_OK

    return _run("demonstrate", p, argv, body)


# -- memory and cells ------------------------------------------------------------------------------------------


def categories(argv: list[str]) -> int:
    """``artgrid categories [--cell C] [--tree]``: a cell's categories as a table or a Ga1 -> Ga2 tree."""
    p = _parser("categories", "Show a cell's learned categories.")
    add_cell(p)
    p.add_argument("--tree", action="store_true", help=doc("draw the Ga1 -> Ga2 tree instead of a table"))

    def body(args: argparse.Namespace) -> int:
        with _client(args) as art:
            tree = art.categories(cell_of(p, args))
        if args.json:
            _print_json(_dump(tree))
        else:
            console = _stdout()
            if args.tree:
                console.print(_categories_tree(tree))
            else:
                console.print(_tree_heading(tree))
                console.print(_categories_table(tree))
        return EXIT_OK

    return _run("categories", p, argv, body)


def cells(argv: list[str]) -> int:
    """``artgrid cells``: list the service's cells with their category and observation counts."""
    p = _parser("cells", "List the cells of the ARTgrid service.")

    def body(args: argparse.Namespace) -> int:
        with _client(args) as art:
            infos = art.cells()
        if args.json:
            _print_json([_dump(c) for c in infos])
        elif infos:
            _stdout().print(_cells_table(infos))
        else:
            _stdout().print("no cells")
        return EXIT_OK

    return _run("cells", p, argv, body)


def _config_arg(text: str) -> CellConfig:
    """``--config``: inline JSON (starting with ``{``) or the path of a JSON file."""
    if text.lstrip().startswith("{"):
        try:
            value = json.loads(text)
        except json.JSONDecodeError as exc:
            raise _FileError(f"--config: invalid JSON: {exc.msg}") from None
    else:
        value = _read_json(Path(text))
    try:
        return CellConfig.model_validate(value)
    except ValidationError as exc:
        raise _FileError(f"--config: {_validation_message(exc)}") from None


def create_cell(argv: list[str]) -> int:
    """``artgrid create-cell --cell C [--config JSON]`` (or ``create-cell C``): create a cell, optionally with its
    own network parameters."""
    p = _parser("create-cell", "Create a cell.")
    add_cell(p, required=True, positional=True)
    p.add_argument(
        "--config",
        help=doc('CellConfig as JSON, e.g. \'{"ga2": {"vigilance": 0.85}}\', or a JSON file', default="defaults"),
    )

    def body(args: argparse.Namespace) -> int:
        cell = cell_of(p, args)
        config = _config_arg(args.config) if args.config is not None else None
        with _client(args) as art:
            info = art.create_cell(cell, config)
        if args.json:
            _print_json(_dump(info))
        else:
            _stdout().print(_cells_table([info]))
        return EXIT_OK

    return _run("create-cell", p, argv, body)


def delete_cell(argv: list[str]) -> int:
    """``artgrid delete-cell --cell C`` (or ``delete-cell C``): delete a cell and all it learned."""
    p = _parser("delete-cell", "Delete a cell and its memory.")
    add_cell(p, required=True, positional=True)

    def body(args: argparse.Namespace) -> int:
        cell = cell_of(p, args)
        with _client(args) as art:
            art.delete_cell(cell)
        if args.json:
            _print_json({"deleted": cell})
        else:
            _stdout().print(f"deleted cell {cell}")
        return EXIT_OK

    return _run("delete-cell", p, argv, body)


def export(argv: list[str]) -> int:
    """``artgrid export [--cell C] OUT``: save a cell's memory to a snapshot file (``-`` for stdout)."""
    p = _parser("export", "Export a cell's memory to a snapshot file.")
    add_cell(p)
    p.add_argument("out", metavar="OUT", help="snapshot file to write, or - for stdout")

    def body(args: argparse.Namespace) -> int:
        cell = cell_of(p, args)
        with _client(args) as art:
            data = art.export_cell(cell)
        if args.out == "-":
            sys.stdout.buffer.write(data)
            sys.stdout.flush()
            return EXIT_OK
        out = Path(args.out)
        try:  # a crash mid-write leaves no truncated snapshot under the name asked for
            write_atomically(out, data)
        except OSError as exc:
            raise _FileError(f"{out}: {exc.strerror or exc}") from None
        if args.json:
            _print_json({"cell": cell, "path": str(out), "bytes": len(data)})
        else:
            _stdout().print(f"exported cell {cell} to {out} ({len(data)} bytes)")
        return EXIT_OK

    return _run("export", p, argv, body)


def import_(argv: list[str]) -> int:
    """``artgrid import --cell C IN [--replace]``: load a snapshot file (``-`` for stdin) into a cell."""
    p = _parser("import", "Import a cell's memory from a snapshot file.")
    add_cell(p, required=True)
    p.add_argument("src", metavar="IN", help="snapshot file, or - for stdin")
    p.add_argument("--replace", action="store_true", help=doc("overwrite the cell if it exists"))

    def body(args: argparse.Namespace) -> int:
        if args.src == "-":
            data = sys.stdin.buffer.read()
        else:
            try:
                data = Path(args.src).read_bytes()
            except OSError as exc:
                raise _FileError(f"{args.src}: {exc.strerror or exc}") from None
        cell = cell_of(p, args)
        with _client(args) as art:
            try:
                info = art.import_cell(cell, data, replace=args.replace)
            except Conflict:
                raise _FileError(f"cell {cell!r} exists already; pass --replace to overwrite it (HTTP 409)") from None
        if args.json:
            _print_json(_dump(info))
        else:
            _stdout().print(_cells_table([info]))
        return EXIT_OK

    return _run("import", p, argv, body)


def _camera_lines(info: CameraInfo) -> list[str]:
    lines = [f"cell {info.cell}: threshold {info.min_confidence:g}"]
    if info.calibrated and info.workspace_corners is not None:
        corners = ", ".join(f"({u:.1f}, {v:.1f})" for u, v in info.workspace_corners)
        found = ", ".join(str(m) for m in info.markers_found or [])
        lines.append(f"calibrated from markers {found} (misfit {info.residual or 0.0:.2f} units)")
        lines.append(f"workspace corners in the image (pixels): {corners}")
    else:
        lines.append("not calibrated: the whole image is the workspace")
    if info.background and info.background_size is not None:
        lines.append(f"empty-table image: {info.background_size[0]} x {info.background_size[1]} pixels")
    return lines


def _show_camera(args: argparse.Namespace, info: CameraInfo) -> int:
    if args.json:
        _print_json(_dump(info))
    else:
        for line in _camera_lines(info):
            _stdout().print(line)
    return EXIT_OK


def _image_arg(path_text: str) -> Path:
    path = Path(path_text)
    _check_image(path)
    return path


def calibrate(argv: list[str]) -> int:
    """``artgrid calibrate IMAGE [--markers ...] [--cell C]``: calibrate the cell's camera from its ArUco markers."""
    p = _parser(
        "calibrate",
        "Calibrate a cell's camera from an image of four ArUco markers (OpenCV 4x4 dictionary) at known workspace "
        "positions; every later image of the cell goes through the fit.",
    )
    add_cell(p)
    p.add_argument("image", metavar="IMAGE", help="PNG or JPEG image showing the markers")
    p.add_argument(
        "--markers",
        metavar="LAYOUT",
        help=doc(
            "marker centres 'ID:X,Y ID:X,Y ...' in workspace units", default="0:-18,-18 1:218,-18 2:218,218 3:-18,218"
        ),
    )
    p.add_argument("--marker-size", type=float, metavar="UNITS", help=doc("side of a marker", default="24"))
    p.add_argument("--dry-run", action="store_true", help=doc("report the fit without storing it"))

    def body(args: argparse.Namespace) -> int:
        image = _image_arg(args.image)
        with _client(args) as art:
            info = art.calibrate(
                image, cell_of(p, args), markers=args.markers, marker_size=args.marker_size, dry_run=args.dry_run
            )
        return _show_camera(args, info)

    return _run("calibrate", p, argv, body)


def background(argv: list[str]) -> int:
    """``artgrid background --cell C EMPTY``: store the cell's empty-table image."""
    p = _parser(
        "background",
        "Store an image of the cell's empty table (same camera, no blocks); detection then tells blocks from it.",
    )
    add_cell(p)
    p.add_argument("image", metavar="EMPTY", help="PNG or JPEG image of the empty table")

    def body(args: argparse.Namespace) -> int:
        image = _image_arg(args.image)
        with _client(args) as art:
            info = art.set_background(image, cell_of(p, args))
        return _show_camera(args, info)

    return _run("background", p, argv, body)

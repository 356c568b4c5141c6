"""Tree dumps with statuses: unicode text and Graphviz dot always; SVG and PNG when Graphviz's
``dot`` is installed.

The dot text is written here rather than by ``py_trees.display.dot_tree`` because that uses node
names as Graphviz ids (a ':' in a constraint sentence becomes a port) and shows no statuses.
The layout runs left to right: a plan is a long row of steps, which top-down makes an image
thousands of pixels wide; left to right it is tall and legible when fitted to a screen.
"""

from __future__ import annotations

import html
import re
import shutil
import subprocess
import textwrap
from collections.abc import Collection
from pathlib import Path

import py_trees
from py_trees.behaviour import Behaviour
from py_trees.common import Status

GRAPHVIZ_HINT = (
    "Graphviz 'dot' not found: wrote .txt and .dot only (install it with: apt-get install graphviz)"
)
STATUS_COLOURS = {
    Status.RUNNING: "#9ecae1",
    Status.SUCCESS: "#a1d99b",
    Status.FAILURE: "#fc9272",
    Status.INVALID: "#eeeeee",
}
HALTED_COLOUR = "#fdd0a2"  # INVALID, but it ran: stopped by its parent (an abort, a replan)
MESSAGE_WIDTH = 36  # characters per line of a node's message in the image
# The files 'doremi-bt run' writes into its dump folder; a new run removes the earlier run's.
RUN_FILES = ("events.jsonl", "record.json", "frames.jsonl", "view.html", "timeline.png")
NUMBERED_DUMP = re.compile(r"^\d{2,}-.+\.(txt|dot|svg|png)$")


def graphviz_available() -> bool:
    return shutil.which("dot") is not None


def clear_run_files(out_dir: str | Path) -> list[Path]:
    """Remove what an earlier run left in ``out_dir`` (its numbered tree dumps, event log, record,
    frames, viewer and timeline) and nothing else; returns the paths removed."""
    out = Path(out_dir)
    if not out.is_dir():
        return []
    removed = []
    for path in out.iterdir():
        if path.is_file() and (path.name in RUN_FILES or NUMBERED_DUMP.match(path.name)):
            path.unlink()
            removed.append(path)
    return removed


def _quote(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'


def _kind(node: Behaviour) -> tuple[str, str]:
    """A symbol and a shape for the node's type, after py_trees' own conventions."""
    if isinstance(node, py_trees.composites.Parallel):
        return "/ /", "parallelogram"
    if isinstance(node, py_trees.composites.Selector):
        return "?", "octagon"
    if isinstance(node, py_trees.composites.Sequence):
        return "->", "box"
    if isinstance(node, py_trees.decorators.Decorator):
        return "-^-", "ellipse"
    return "", "ellipse"


def _legend(caption: str) -> str:
    """An HTML-like graph label: the caption (tick, sim time) above a key to colours and shapes."""
    cells = "".join(
        f'<TD BGCOLOR="{STATUS_COLOURS[s]}">{s.name.lower()}</TD>'
        for s in (Status.RUNNING, Status.SUCCESS, Status.FAILURE)
    )
    cells += f'<TD BGCOLOR="{HALTED_COLOUR}" STYLE="dashed">halted (ran, then stopped)</TD>'
    cells += f'<TD BGCOLOR="{STATUS_COLOURS[Status.INVALID]}">never ran</TD>'
    shapes = "? selector (octagon) | -&gt; sequence (box) | / / parallel | -^- decorator | leaf (ellipse)"
    return (
        f'<<TABLE BORDER="0" CELLSPACING="4"><TR><TD COLSPAN="5"><B>{html.escape(caption)}</B></TD></TR>'
        f'<TR>{cells}</TR><TR><TD COLSPAN="5">{shapes}</TD></TR></TABLE>>'
    )


def dot_text(
    root: Behaviour, title: str = "tree", ran: Collection[object] = (), caption: str | None = None
) -> str:
    """Graphviz source for a tree, each node filled by its status and showing its message.
    ``ran`` holds the ids (``node.id``) of nodes that have been ticked: those now INVALID were
    halted and are drawn dashed, apart from those that never ran."""
    lines = [
        f"digraph {_quote(title)} {{",
        "  ordering=out; rankdir=LR; nodesep=0.15; ranksep=0.3;",
        f"  labelloc=t; fontname=Helvetica; fontsize=12; label={_legend(caption or title)};",
        '  node [fontname="Helvetica", fontsize=10, style=filled];',
    ]
    ids: dict[int, str] = {}

    def visit(node: Behaviour) -> None:
        ids[id(node)] = f"n{len(ids)}"
        symbol, shape = _kind(node)
        halted = node.status == Status.INVALID and node.id in ran
        state = "INVALID: halted" if halted else node.status.name
        label = f"{symbol} {node.name}".strip() + f"\n[{state}]"
        if node.feedback_message:
            label += "\n" + "\n".join(textwrap.wrap(node.feedback_message, MESSAGE_WIDTH)[:3])
        fill = HALTED_COLOUR if halted else STATUS_COLOURS[node.status]
        style = ', style="filled,dashed", penwidth=2' if halted else ""
        lines.append(
            f"  {ids[id(node)]} [label={_quote(label)}, shape={shape}, fillcolor={_quote(fill)}{style}];"
        )
        for child in node.children:
            visit(child)
            lines.append(f"  {ids[id(node)]} -> {ids[id(child)]};")

    visit(root)
    lines.append("}")
    return "\n".join(lines) + "\n"


def write_tree_dumps(
    root: Behaviour,
    out_dir: str | Path,
    stem: str,
    images: bool = True,
    ran: Collection[object] = (),
    caption: str | None = None,
) -> list[Path]:
    """Write ``stem.txt`` and ``stem.dot`` (with statuses), plus ``stem.svg`` and ``stem.png`` when
    Graphviz is present and ``images`` is set. Returns the paths written. ``ran`` and ``caption``
    are as for :func:`dot_text`."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    text_path = out / f"{stem}.txt"
    header = f"{caption}\n" if caption else ""
    text_path.write_text(
        header + py_trees.display.unicode_tree(root, show_status=True) + "\n", encoding="utf-8"
    )
    dot_path = out / f"{stem}.dot"
    dot_path.write_text(dot_text(root, stem, ran, caption), encoding="utf-8")
    written = [text_path, dot_path]
    if images and graphviz_available():
        for fmt in ("svg", "png"):
            target = out / f"{stem}.{fmt}"
            subprocess.run(
                ["dot", f"-T{fmt}", str(dot_path), "-o", str(target)], check=True, capture_output=True
            )
            written.append(target)
    return written

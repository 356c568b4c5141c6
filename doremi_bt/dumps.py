"""Tree dumps with statuses: unicode text and Graphviz dot always; SVG and PNG when Graphviz's
``dot`` is installed.

The dot text is written here rather than by ``py_trees.display.dot_tree`` because that uses node
names as Graphviz ids (a ':' in a constraint sentence becomes a port) and shows no statuses.
"""

from __future__ import annotations

import shutil
import subprocess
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


def graphviz_available() -> bool:
    return shutil.which("dot") is not None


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


def dot_text(root: Behaviour, title: str = "tree") -> str:
    """Graphviz source for a tree, each node filled by its status."""
    lines = [
        f"digraph {_quote(title)} {{",
        "  ordering=out;",
        '  node [fontname="Helvetica", fontsize=10, style=filled];',
    ]
    ids: dict[int, str] = {}

    def visit(node: Behaviour) -> None:
        ids[id(node)] = f"n{len(ids)}"
        symbol, shape = _kind(node)
        label = f"{symbol} {node.name}".strip() + f"\n[{node.status.name}]"
        fill = STATUS_COLOURS[node.status]
        lines.append(f"  {ids[id(node)]} [label={_quote(label)}, shape={shape}, fillcolor={_quote(fill)}];")
        for child in node.children:
            visit(child)
            lines.append(f"  {ids[id(node)]} -> {ids[id(child)]};")

    visit(root)
    lines.append("}")
    return "\n".join(lines) + "\n"


def write_tree_dumps(root: Behaviour, out_dir: str | Path, stem: str, images: bool = True) -> list[Path]:
    """Write ``stem.txt`` and ``stem.dot`` (with statuses), plus ``stem.svg`` and ``stem.png`` when
    Graphviz is present and ``images`` is set. Returns the paths written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    text_path = out / f"{stem}.txt"
    text_path.write_text(py_trees.display.unicode_tree(root, show_status=True) + "\n", encoding="utf-8")
    dot_path = out / f"{stem}.dot"
    dot_path.write_text(dot_text(root, stem), encoding="utf-8")
    written = [text_path, dot_path]
    if images and graphviz_available():
        for fmt in ("svg", "png"):
            target = out / f"{stem}.{fmt}"
            subprocess.run(
                ["dot", f"-T{fmt}", str(dot_path), "-o", str(target)], check=True, capture_output=True
            )
            written.append(target)
    return written

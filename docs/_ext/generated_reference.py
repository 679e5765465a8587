"""Pages generated when the site is built, so they cannot drift from what they describe.

``{cli-reference}``: the ``--help`` of ``cosim`` and of every one of its commands, taken from
the argparse parser the command itself uses, at a fixed width of ``HELP_COLUMNS``.

``{fmu-reference}``: one table per FMU in the FMU folder (``smartplate_fmus`` in ``conf.py``,
``-D smartplate_fmus=DIR`` on the command line; default: the folder ``cosim`` uses, where the
FMUs are built if missing), listing every model variable with its causality, variability, type,
unit, start value, bounds and description, as the FMU's ``modelDescription.xml`` declares them.
"""

from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from docutils import nodes
from docutils.parsers.rst import Directive
from sphinx.application import Sphinx

HELP_COLUMNS = 100
FMU_COLUMNS = ("name", "causality", "variability", "type", "unit", "start", "min", "max",
               "description")


@contextmanager
def help_width(columns: int):
    """argparse wraps help at $COLUMNS; the reference and its test use the same width."""
    previous = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = str(columns)
    try:
        yield
    finally:
        if previous is None:
            del os.environ["COLUMNS"]
        else:
            os.environ["COLUMNS"] = previous


def command_helps() -> list[tuple[str, str]]:
    """(command line, --help text) of ``cosim`` and of each of its commands, in parser order."""
    import argparse

    from cosim.cli import parser

    with help_width(HELP_COLUMNS):
        top = parser()
        helps = [("cosim", top.format_help())]
        for action in top._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, sub in action.choices.items():
                    helps.append((f"cosim {name}", sub.format_help()))
    return helps


def section(title: str, *children: nodes.Node) -> nodes.section:
    node = nodes.section(ids=[nodes.make_id(title)], names=[nodes.fully_normalize_name(title)])
    node += nodes.title(title, title)
    for child in children:
        node += child
    return node


class CliReference(Directive):
    """The help of every cosim command, one section each."""

    def run(self) -> list[nodes.Node]:
        import cosim.cli

        env = self.state.document.settings.env
        for source in Path(cosim.cli.__file__).parent.glob("*.py"):
            env.note_dependency(str(source))  # rebuilt when the parser changes
        return [section(command, nodes.literal_block(text, text, language="text",
                                                     classes=["cli-help"]))
                for command, text in command_helps()]


def variable_rows(fmu: Path) -> list[tuple[str, ...]]:
    """One row of ``FMU_COLUMNS`` per model variable of an FMU, in declaration order."""
    from cosim.fmi import model_description

    rows = []
    for v in model_description(fmu).modelVariables:
        declared = v.declaredType
        unit = v.unit or (declared.unit if declared is not None else None)
        rows.append((v.name, v.causality, v.variability, v.type, text(unit), text(v.start),
                     text(v.min), text(v.max), text(v.description)))
    return rows


def text(value: Any) -> str:
    return "" if value is None else str(value)


def table(header: tuple[str, ...], rows: list[tuple[str, ...]], classes: list[str]) -> nodes.table:
    group = nodes.tgroup(cols=len(header))
    for _ in header:
        group += nodes.colspec(colwidth=1)
    head = nodes.thead()
    head += row_node(header)
    group += head
    body = nodes.tbody()
    for row in rows:
        body += row_node(row)
    group += body
    node = nodes.table(classes=classes)
    node += group
    return node


def row_node(cells: tuple[str, ...]) -> nodes.row:
    row = nodes.row()
    for cell in cells:
        entry = nodes.entry()
        entry += nodes.paragraph(cell, cell)
        row += entry
    return row


class FmuReference(Directive):
    """Every variable of every FMU in the configured folder, one section per FMU."""

    def run(self) -> list[nodes.Node]:
        from cosim.fmi import model_description
        from cosim.locate import ensure_fmus

        folder = Path(self.state.document.settings.env.config.smartplate_fmus)
        ensure_fmus(folder, quiet=True)
        sections = []
        env = self.state.document.settings.env
        # The plate first, then the controllers; the page is rebuilt when an FMU changes.
        for fmu in sorted(folder.glob("*.fmu"), key=lambda f: (f.stem != "Plate", f.name)):
            env.note_dependency(str(fmu))
            md = model_description(fmu)
            intro = (f"{(md.description or fmu.stem).rstrip('.')}. FMI {md.fmiVersion} "
                     "Co-Simulation, model "
                     f"identifier {md.coSimulation.modelIdentifier}, "
                     f"{len(md.modelVariables)} variables, generated by "
                     f"{md.generationTool}.").strip()
            sections.append(section(fmu.name, nodes.paragraph(intro, intro),
                                    table(FMU_COLUMNS, variable_rows(fmu), ["fmu-variables"])))
        if not sections:
            raise self.error(f"no FMUs in {folder}")
        return sections


def default_fmu_folder() -> str:
    from cosim.build import DEFAULT_FMUS

    return str(DEFAULT_FMUS)


def setup(app: Sphinx) -> dict[str, Any]:
    app.add_config_value("smartplate_fmus", default_fmu_folder(), "env", [str])
    app.add_directive("cli-reference", CliReference)
    app.add_directive("fmu-reference", FmuReference)
    return {"parallel_read_safe": True, "parallel_write_safe": True}

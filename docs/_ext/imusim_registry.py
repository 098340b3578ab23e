"""Reference pages generated from the live package, so that they follow the code.

``.. imusim-api::`` lists every name of ``import imusim as im`` (``imusim._API``) with a link, and
documents those whose defining module has no reference page of its own (``:elsewhere:``).
``.. estimator-registry::`` documents every built-in estimator of ``imusim.estimators.REGISTRY``,
grouped by the module that registers it: its parameters (name, default, unit, meaning), the
module's docstring (the math) and the function's. Adding, renaming or merging an estimator module
therefore needs no edit here or in the pages.
"""

from __future__ import annotations

import importlib
import inspect
import sys

from docutils import nodes
from docutils.statemachine import StringList
from sphinx.util.docutils import SphinxDirective
from sphinx.util.nodes import nested_parse_with_titles


def _first_paragraph(obj) -> str:
    """The first paragraph of ``obj``'s docstring."""
    doc = inspect.getdoc(obj) or ""
    return doc.strip().split("\n\n")[0]


def _autodoc(target: str, obj) -> list[str]:
    if inspect.isclass(obj):
        kind = "autoexception" if issubclass(obj, BaseException) else "autoclass"
        return [f".. {kind}:: {target}", "   :members:", ""]
    return [f".. autofunction:: {target}", ""]


def _cell(text: str) -> str:
    """Plain text as one line of a list-table cell: rst's markup characters escaped (a Param's
    description is prose, where ``|acc|`` means a norm, not a substitution)."""
    text = " ".join(str(text).split())
    for ch in "\\`*_|[]<>":
        text = text.replace(ch, "\\" + ch)
    if text[:1] in ("-", "+", "#", "=", ":", "."):  # a unit "-" would start a bullet list
        text = "\\" + text
    return text or "\\ "


class _Generated(SphinxDirective):
    has_content = False

    def _depend_on(self, *modules) -> None:
        # an incremental build re-reads the page when the code it is generated from changes
        for module in (*modules, sys.modules[__name__]):
            self.env.note_dependency(inspect.getfile(module))

    def _parse(self, lines: list[str]) -> list[nodes.Node]:
        source = self.get_source_info()[0]
        content = StringList(lines, source=source)
        holder = nodes.section()
        holder.document = self.state.document
        nested_parse_with_titles(self.state, content, holder)
        return holder.children


class ImusimApi(_Generated):
    option_spec = {"elsewhere": lambda text: text.split()}

    def run(self):
        import imusim

        elsewhere = set(self.options.get("elsewhere", []))
        self._depend_on(imusim)
        lines = [
            ".. list-table::",
            "   :header-rows: 1",
            "   :widths: 25 75",
            "",
            "   * - ``im.`` name",
            "     - what it is",
        ]
        here = []
        for name in sorted(imusim._API, key=str.lower):
            module = imusim._API[name]
            obj = getattr(importlib.import_module(module), name)
            # the docstring's own reST, on one line
            summary = " ".join(_first_paragraph(obj).split()) or "\\ "
            lines += [f"   * - :py:obj:`~{module}.{name}`", f"     - {summary}"]
            if module not in elsewhere:
                here.append((module, name, obj))
        lines.append("")
        by_module: dict[str, list] = {}
        for module, name, obj in here:
            by_module.setdefault(module, []).append((name, obj))
        for module in sorted(by_module):
            title = f"From ``{module}``"
            lines += [title, "-" * len(title), "", f".. module:: {module}", "   :no-index:", ""]
            for name, obj in by_module[module]:
                lines += _autodoc(f"{module}.{name}", obj)
        return self._parse(lines)


def _definition(module: str, spec) -> list[str]:
    """A built-in's one definition, its block form, documented under the name the module gives
    it (there the name is the registered spec, a callable object autodoc cannot introspect)."""
    import inspect

    from numpydoc.docscrape_sphinx import SphinxFunctionDoc

    func = spec.blocks if spec.blocks is not None else spec.func
    body = str(SphinxFunctionDoc(func, config={"use_plots": False}))
    lines = [f".. py:function:: {func.__name__}{inspect.signature(func)}", "   :module: " + module, ""]
    lines += [f"   {line}" if line else "" for line in body.splitlines()]
    return lines + [""]


class EstimatorRegistry(_Generated):
    def run(self):
        from imusim.estimators import REGISTRY

        by_module: dict[str, list] = {}
        for name in sorted(REGISTRY):
            spec = REGISTRY[name]
            by_module.setdefault(spec.func.__module__, []).append(spec)
        self._depend_on(*(sys.modules[m] for m in by_module))
        lines: list[str] = []
        for module in sorted(by_module, key=lambda m: by_module[m][0].name):
            specs = by_module[module]
            title = ", ".join(f"``{s.name}``" for s in specs)
            lines += [title, "-" * len(title), ""]
            for spec in specs:
                needs = "gyro, accelerometer and magnetometer" if spec.uses_mag else "gyro and accelerometer"
                lines += [
                    f"``{spec.name}``: {_cell(spec.summary.rstrip('.'))}. Uses the {needs}; gives {', '.join(spec.outputs)}.",
                    "",
                ]
                if spec.params:
                    lines += [
                        ".. list-table::",
                        "   :header-rows: 1",
                        "   :widths: 15 15 12 58",
                        "",
                        "   * - parameter",
                        "     - default",
                        "     - unit",
                        "     - meaning",
                    ]
                    for p in spec.params:
                        lines += [
                            f"   * - ``{p.name}``",
                            f"     - ``{p.default!r}``",
                            f"     - {_cell(p.unit)}",
                            f"     - {_cell(p.description)}",
                        ]
                    lines.append("")
            lines += [f".. automodule:: {module}", ""]
            for spec in specs:
                lines += _definition(module, spec)
        return self._parse(lines)


def setup(app):
    app.add_directive("imusim-api", ImusimApi)
    app.add_directive("estimator-registry", EstimatorRegistry)
    return {"parallel_read_safe": True, "parallel_write_safe": True}

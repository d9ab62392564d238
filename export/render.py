"""The template layer: one Jinja2 template per generated C file (export/templates/), filled with
values and with C text made by `cgen`. An undefined name is an error, so a template and its
caller cannot drift apart silently; no autoescaping (the output is C, not HTML)."""

from __future__ import annotations

import functools
from typing import Any

from .cgen import c_float, c_int, c_string


@functools.cache
def _environment() -> Any:
    """The Jinja2 environment, made on first use: running a bundle imports this module's
    neighbours but renders nothing, and needs no jinja2 (a training-side dependency)."""
    import jinja2

    env = jinja2.Environment(
        loader=jinja2.PackageLoader("csched.export", "templates"),
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
        keep_trailing_newline=True,
        autoescape=False,
    )
    env.filters.update(c_float=c_float, c_int=c_int, c_string=c_string)
    return env


def render(template: str, **context: Any) -> str:
    """The text of `templates/<template>` filled with `context`."""
    return str(_environment().get_template(template).render(**context))

"""Options shared by the commands that read an environment, and the gate parameter types.

`InputSpec` and `OutputPath` are the click types of every command's IN and OUT: converting a
value runs the input gate (bake.gates.inputs) or the output gate's per-path checks, and
`bake.cli` checks a command's outputs against its inputs before the command runs
(bake.gates.outputs.check), so a new command that uses these types cannot skip either gate.
"""

import os
import stat

import click

from bake.ingest import FROM_CHOICES, NONFINITE_POLICIES, WORKING_SPACES


def input_options(f):
    """--from, --nonfinite, --colorspace, --working-space for a command with an IN argument."""
    f = click.option("--working-space", type=click.Choice(sorted(WORKING_SPACES)), default="lin_rec709", show_default=True,
                     help="Colour space everything is converted into.")(f)
    f = click.option("--colorspace", default=None, metavar="NAME",
                     help="Colour space of the input (an OCIO name); default: linear for float files, sRGB for 8/16-bit.")(f)
    f = click.option("--nonfinite", type=click.Choice(NONFINITE_POLICIES), default="error", show_default=True,
                     help="NaN, infinite or negative pixels: fail, or replace (logged with a count).")(f)
    f = click.option("--from", "from_layout", type=click.Choice(FROM_CHOICES), default=None,
                     help="Layout of IN (default: detected from the aspect ratio).")(f)
    return f


def require_plots(where, instead):
    """The report's plots and the .png preview draw with matplotlib, the optional extra `report`
    (a core install leaves it out: it is a third of the install's time); refuse without it."""
    import importlib.util

    if importlib.util.find_spec("matplotlib") is None:
        from bake.errors import ConfigError

        raise ConfigError(where, f"the figures need matplotlib (expected `pip install bake-ibl[report]`, or {instead})")


def load_input(src, from_layout, nonfinite, colorspace, working_space):
    from bake import ingest

    return ingest.load(src, from_layout=from_layout, nonfinite=nonfinite, colorspace=colorspace, working=working_space)


class InputSpec(click.ParamType):
    """An input: a regular file, a folder of faces, a `{face}` pattern or procedural:NAME."""

    name = "input"

    def convert(self, value, param, ctx):
        from bake.gates import inputs

        inputs.check(value)
        return str(value)


class OutputPath(click.ParamType):
    """An output file (or a `{face}` / `{level}` / `{table}` pattern): its folder exists and is
    writable, and it is not a folder or a device that a rename would replace."""

    name = "output"

    def convert(self, value, param, ctx):
        from bake.errors import BakeError
        from bake.fileio import check_writable

        value = str(value)
        if not value.strip() or value.endswith(os.sep):
            raise BakeError(value or "OUT", "is not a file name (expected a file path such as out/sky.exr)")
        try:
            st = os.stat(value)
        except OSError:
            st = None
        if st is not None and not stat.S_ISREG(st.st_mode):
            from bake.gates.inputs import kind_of

            what = "a folder" if stat.S_ISDIR(st.st_mode) else kind_of(st.st_mode)
            raise BakeError(value, f"is {what} (expected a regular file to write, or a new name)")
        check_writable(value)
        return value


def product_options(product, *names, **overrides):
    """click options generated from a product's Settings fields (bake.products): `--min-size` for
    `min_size`, its type or choices, default and help come from the setting, so the CLI and a
    config offer the same values. `overrides[name]` replaces what differs on the command line (a
    CLI default where the config's comes from a preset, a longer help). Ranges stay with the
    product's validate(), so an out-of-range value is the same `error:` (exit 1) in both."""
    def decorate(f):
        import dataclasses

        from bake.products import get

        fields = {fl.name: fl for fl in dataclasses.fields(get(product).Settings)}
        for name in reversed(names):
            fl = fields[name]
            meta = fl.metadata["bake"]
            kw = {"default": fl.default_factory() if fl.default_factory is not dataclasses.MISSING else fl.default,
                  "help": meta["help"]}
            if meta["choices"] is not None:
                kw["type"] = click.Choice(meta["choices"])
            elif meta["type"] in ("integer", "number"):
                kw["type"] = int if meta["type"] == "integer" else float
            kw.update(overrides.get(name, {}))
            kw.setdefault("show_default", kw["default"] is not None)
            f = click.option("--" + name.replace("_", "-"), name, **kw)(f)
        return f

    return decorate

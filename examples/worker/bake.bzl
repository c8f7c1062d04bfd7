"""Bazel rules that bake image-based lighting assets through `bake worker` (a persistent worker).

Not run in bake's CI (no Bazel there): written against Bazel's documented worker interface
(https://bazel.build/remote/creating, the JSON protocol): the action's arguments go into a
params file ("@file", one argument per line); with the worker strategy Bazel starts
`bake worker --persistent_worker` once and sends each action's arguments as a WorkRequest.
With workers off, Bazel runs `bake worker @params`, which is exactly `bake <arguments>`.

    load("//:bake.bzl", "bake_specular", "bake_irradiance")
    bake_specular(name = "sky_cube", src = "sky.hdr", size = 256)          # -> sky_cube.ktx2
    bake_irradiance(name = "sky_sh", src = "sky.hdr", basis = "sh2")         # -> sky_sh.json

`bake` must be on the PATH of the action (or set `bake` to a label of it); BUILD.example shows a
package using both rules. Run with:  bazel build --experimental_worker_allow_json_protocol ...
on Bazel 5 (JSON is the default-off experiment there; Bazel 6+ accept "requires-worker-protocol").
"""

def _bake_action(ctx, out, arguments):
    args = ctx.actions.args()
    args.add_all(arguments)
    args.use_param_file("@%s", use_always = True)  # workers read their arguments from the request
    args.set_param_file_format("multiline")  # one argument per line, what `bake worker @file` reads
    ctx.actions.run(
        executable = ctx.executable.bake if ctx.attr.bake else "bake",
        arguments = ["worker", args],
        inputs = [ctx.file.src],
        outputs = [out],
        mnemonic = "Bake",
        progress_message = "Baking %s" % out.short_path,
        execution_requirements = {
            "supports-workers": "1",  # singleplex: one worker process per concurrent action
            "requires-worker-protocol": "json",
        },
    )

_COMMON = {
    "src": attr.label(allow_single_file = True, mandatory = True, doc = "The environment (.hdr, .exr, ...)."),
    "bake": attr.label(executable = True, cfg = "exec", doc = "The bake executable (default: bake on the PATH)."),
}

def _specular_impl(ctx):
    out = ctx.actions.declare_file(ctx.label.name + "." + ctx.attr.ext)
    _bake_action(ctx, out, ["specular", ctx.file.src.path, out.path, "--size", str(ctx.attr.size)])
    return [DefaultInfo(files = depset([out]))]

bake_specular = rule(
    implementation = _specular_impl,
    attrs = dict(_COMMON, **{
        "size": attr.int(default = 256, doc = "Cube size of mip 0."),
        "ext": attr.string(default = "ktx2", values = ["ktx2", "dds", "exr"], doc = "The container."),
    }),
    doc = "A prefiltered specular chain of `src` (bake specular).",
)

def _irradiance_impl(ctx):
    out = ctx.actions.declare_file(ctx.label.name + ".json")
    _bake_action(ctx, out, ["irradiance", ctx.file.src.path, out.path, "--basis", ctx.attr.basis])
    return [DefaultInfo(files = depset([out]))]

bake_irradiance = rule(
    implementation = _irradiance_impl,
    attrs = dict(_COMMON, **{
        "basis": attr.string(default = "sh2", doc = "Bases, comma-separated (bake irradiance --basis)."),
    }),
    doc = "Diffuse irradiance coefficients of `src` (bake irradiance).",
)

"""Sub-commands of `bake`. Each module exposes a click command named `command`; the module
name (underscores as dashes) is the command name."""

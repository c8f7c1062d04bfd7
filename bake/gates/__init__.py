"""The two gates every command and the config runner pass through.

    argv / config ──> input gate ──> read ──> products ──> output gate ──> files
                      (inputs.py)                          (outputs.py)

- **Input gate** (`bake.gates.inputs`): an input is a regular file, a folder of faces, a
  `{face}` pattern of regular files, or a procedural spec whose every parameter is in range; a
  named pipe, a character or block device or a socket is refused before it is opened (reading
  one would hang or never end). Every read size (an image's header, a procedural or output
  size) is turned into a memory estimate and refused when it exceeds the budget
  (`bake.gates.budget`), before anything is allocated.
- **Output gate** (`bake.gates.outputs`): outputs are resolved (symlinks, `./x`, `a/../x`)
  and refused when two of them are the same file, when one is an input of the same run, or
  when a config names a path outside its output folder. `bake.fileio` refuses at write time to
  replace any file this process has read as an input, so a side file that no validation
  foresaw cannot overwrite an input either.

The click parameter types in `bake.cli.commands._common` (`InputSpec`, `OutputPath`) put every
command through both; `tests/gates/test_hostile.py` checks that every command's IN and OUT arguments
use them.
"""

"""Sub-commands of the `patrol` CLI, one module per stage."""

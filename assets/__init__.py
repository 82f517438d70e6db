"""MJCF data of the scene (one folder per thing, each with a README on provenance). Read only by
`elden_kitchen.scene`, the composition point."""

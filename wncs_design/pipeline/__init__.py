"""The whole pipeline: stages, manifest, `wncs run`."""

"""The YAML system spec: load and validate with file:line: field errors."""

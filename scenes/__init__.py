"""Package data: the shipped scene YAML files."""

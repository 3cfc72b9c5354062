"""Package data: URDFs, meshes and the default platform configuration."""

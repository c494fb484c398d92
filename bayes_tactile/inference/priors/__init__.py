"""Prior distributions of the model parameters, read from declarative TOML files."""

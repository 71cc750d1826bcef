"""Package data: vehicle parameters (TOML)."""

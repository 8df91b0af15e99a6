"""The io layer: specs (YAML, URDF) in, results (CSV, MCAP, figures) out.  Uses `core`,
never `app`."""

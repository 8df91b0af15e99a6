"""The app layer: the single-run pipeline, batches and the command line.  Uses `core`
and `io`."""

"""The numbered DoGFlow stages, each a pure function of arrays and a config (see dogflow.pipeline)."""

"""A tuning run and its folder: the config schema, the tuning loop, continuation, the verdict."""

"""The two algorithms as pure ``init``/``step`` pairs (FIT and the PETS baseline), their run
configuration, the shared evaluation protocol, the one builder and multi-device sharding."""

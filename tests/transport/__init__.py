"""The zenoh transport: worker processes, the coordinator's worker pool, the local launcher."""

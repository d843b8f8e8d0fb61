"""The ``stamp`` command line: the one place that wires every layer together (the symbolic
solver, the coordinator, workers, domains, the HTTP service and its clients). Each
sub-command imports what it needs when it runs, so ``stamp ssp`` loads neither zenoh nor the
worker modules."""

"""The long-lived service: many problems on one scheduler, their records, events and
persistence (``hub``), what a problem request is (``requests``), and the wiring of session,
pool, local workers, scheduler thread and store (``runtime``). The HTTP layer is
``coordinator.api``."""

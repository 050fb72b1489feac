"""The campaign: evidence that NeedleGuide holds under faults, bad input, load and soak.

Owns the fault scenarios (a killed or frozen driver, a restarted router, a broken optimiser, a delayed
and lossy link, a killed front door), the garbage publisher, the load and soak runs, and the figures
they measure. Each scenario is a function that runs the real system (the launcher, one OS process per
service, real Zenoh over loopback TCP) and returns an :class:`~app.campaign.results.ItemResult` with
the measured figures and the checks they pass or fail; ``needleguide campaign --minutes M --json``
runs them all and prints every figure, ``tests/campaign`` runs their short versions in CI.

Sits above :mod:`app.services` and :mod:`app.api`: it may import anything of the app, and nothing of the
app imports it. Safety figures are counted in periods from message stamps and sequence numbers, never
judged by wall-clock speed.
"""

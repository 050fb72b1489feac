"""Services: one module per process (sim, optimiser, guidance, dashboard, api) and the launcher.

Owns: gluing the pure computation (grasp, optimiser, control, sim) to the bus. Each service runs in
its own OS process (``needleguide service NAME --connect ENDPOINT``) so that the 1 kHz guidance loop
never waits on the optimiser, the UI or another service's GIL. Talks to the wire only through
:mod:`app.bus`; never formats a key or builds a payload itself.
"""

"""The 3D dashboard (viser): scene geometry, per-role operator controls, the dashboard service.

Owns: pure functions that turn bus state into scene geometry (:mod:`instrument`, :mod:`needle`,
:mod:`costband`, :mod:`heatmap`, :mod:`force`, :mod:`site`, :mod:`colors`), a connection's role and user
(:mod:`roles`; what a role may do is :mod:`app.permissions`, shared with the REST API) and the gains form
(:mod:`gains_form`); these import no I/O and are tested without viser. :mod:`gate` (the listener that admits
only the front door), :mod:`painter` (scene nodes), :mod:`panel` (per-client GUI) and :mod:`service` import
viser; only :mod:`service` touches the bus. Must not import app.api or the other services.
"""

from app.dashboard.errors import DashboardError, PermissionRefused

__all__ = ["DashboardError", "PermissionRefused"]

"""The 3D dashboard (viser): scene geometry, per-role operator controls, the dashboard service.

Owns: pure functions that turn bus state into scene geometry (:mod:`instrument`, :mod:`needle`,
:mod:`costband`, :mod:`heatmap`, :mod:`force`, :mod:`site`, :mod:`colors`), the role rules
(:mod:`roles`) and the gains form (:mod:`gains_form`); these import no I/O and are tested without
viser. :mod:`painter` (scene nodes), :mod:`panel` (per-client GUI) and :mod:`service` import viser;
only :mod:`service` touches the bus. Must not import app.api or the other services.
"""

from app.dashboard.errors import DashboardError, PermissionRefused

__all__ = ["DashboardError", "PermissionRefused"]

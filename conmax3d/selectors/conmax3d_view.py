"""The default selector's former module, for the typed import the README has shown:
``from conmax3d.selectors.conmax3d_view import ConMax3DView``.

The class is :class:`conmax3d.selectors.conmax3d.ConMax3D` (registered as ``conmax3d``);
new code imports it from there.
"""

from conmax3d.selectors.conmax3d import ConMax3D as ConMax3DView

__all__ = ["ConMax3DView"]

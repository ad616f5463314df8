"""Standard quantities of rail roughness and corrugation acceptance (see docs/standards.md).

=====================================  ==============================================
module                                 contents
=====================================  ==============================================
:mod:`~corrmeas.standards.en15610`     spike removal, curvature processing, Method A
:mod:`~corrmeas.standards.iso3095`     ISO 3095 limit spectrum and exceedance
:mod:`~corrmeas.standards.acceptance`  band acceptance per stretch (EN 13231-3 style)
:mod:`~corrmeas.standards.defects`     dip geometry, 2α, P1 and P2 at welds and joints
:mod:`~corrmeas.standards.grinding`    the grinding list: stretches to treat, CSV, table
=====================================  ==============================================

The submodules are not imported here (they pull in scipy), so importing the
package is cheap; import what you need from them.
"""

"""Reports built on the standards: the offline HTML page and what ``corrmeas report`` reads.

Modules: :mod:`~corrmeas.reporting.inputs` (replay report and profile export),
:mod:`~corrmeas.reporting.html` (the page), :mod:`~corrmeas.reporting.cli` (``corrmeas
roughness`` and ``corrmeas report``). The grinding list it writes is
:mod:`corrmeas.standards.grinding`. Nothing is imported here, so that the CLI stays quick
to start.
"""

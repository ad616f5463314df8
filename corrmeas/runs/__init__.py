"""Work across runs, above the single replay: trends between runs (:mod:`.trends`),
fixed wavelength or fixed frequency across speeds (:mod:`.diagnosis`), and their command
front ends ``corrmeas compare`` and ``corrmeas diagnose`` (:mod:`.compare`). A run reaches
them through :func:`corrmeas.offline.replay` or as the files a replay wrote."""

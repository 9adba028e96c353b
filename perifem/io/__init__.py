"""Output: XDMF time series (:mod:`.xdmf`)."""

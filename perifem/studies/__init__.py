"""Study tools on top of runs: pull-out tests of settled piles (:mod:`.pullout`), shape-level
statistics (:mod:`.statistics`), design helpers (:mod:`.design`) and the provenance of result
files (:mod:`.provenance`)."""

"""Study tools on top of runs: pull-out tests of settled piles (:mod:`.pullout`), shape-level
statistics (:mod:`.statistics`) and the provenance of result files (:mod:`.provenance`)."""

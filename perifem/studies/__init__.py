"""Study tools on top of runs: pull-out tests of settled piles (:mod:`.pullout`), shape-level
statistics (:mod:`.statistics`), design helpers (:mod:`.design`), the provenance of result
files (:mod:`.provenance`), the 2D settling study's shapes, scenes and runs (:mod:`.settling`) and
its report (:mod:`.settling_report`), and the stiff-crosses scene shared by the rigid-against-PD
benchmark and validations (:mod:`.stiff_crosses`)."""

# %% [markdown]
# # Results that match the code
#
# Names every result file under the folders given that is older than the measure or solver code
# it depends on, or records no commit (`perifem.studies.provenance`). Run from the repository root:
#
#     .venv/bin/python experiments/results_check.py experiments/results
#
# Exit status 1 when any file is named.


# %%
import sys

from perifem.studies.provenance import main

if __name__ == "__main__":
    sys.exit(main())

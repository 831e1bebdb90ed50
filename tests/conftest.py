import os

os.environ.setdefault("LFTOOLS_QUIET", "1")

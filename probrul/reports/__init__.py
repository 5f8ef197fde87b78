"""Report writers: each takes results and writes markdown, JSON, netCDF or PNG; none trains,
calibrates or reads data. Shared helpers (atomic figure, JSON and text writes) are ``_common``."""

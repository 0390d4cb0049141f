"""The incident data: ingest of raw crime files, admin-unit joins, downloads, the synthetic log, exploration."""

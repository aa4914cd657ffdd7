"""Plumbing every layer may use: atomic writes and hashing (:mod:`.atomic`), progress lines
(:mod:`.progress`), threads, precision and device (:mod:`.hardware`), the repository root and
build folder (:mod:`.repository`). Nothing here knows about motion."""

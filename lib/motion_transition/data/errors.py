"""The data sets' error, :class:`DataError`, in a module of its own: :mod:`.datasets` builds the
data sets and imports :mod:`.generic_bvh`, and both raise it (importing it from
:mod:`.datasets` would close an import circle). ``motion_transition.data.datasets.DataError`` is
the same class."""


class DataError(ValueError):
    """A data set that cannot be built; the message names the file or folder."""

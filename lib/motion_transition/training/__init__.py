"""Training both networks with one loop (:mod:`.trainer`; its config :mod:`.config`, its CSV log
:mod:`.log`, its windows :mod:`.windows`), its loss terms (:mod:`.losses`)
and timed comparisons of its speed settings (:mod:`.speed`). Nothing below imports it."""

"""Training both networks with one loop (:mod:`.trainer`), its loss terms (:mod:`.losses`)
and timed comparisons of its speed settings (:mod:`.speed`). Nothing below imports it."""

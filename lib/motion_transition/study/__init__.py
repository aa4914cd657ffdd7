"""Running the study: the notebook runner (:mod:`.runner`), the notebooks as files and their
pairing (:mod:`.notebooks`), publishing reports and the report index (:mod:`.reports`), the
profiles (:mod:`.profiles`), the ablation sweeps (:mod:`.sweeps`, command line
:mod:`.sweep_cli`) with their tables and figures (:mod:`.sweep_results`), and plotting helpers
(:mod:`.plots`). The top layer of the library: it may import anything below, nothing below
imports it."""

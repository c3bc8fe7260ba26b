"""Running FMUs: one loaded instance (:mod:`.instance`), the washout -> platform master
loop (:mod:`.master`, with its C core ``cosim_loop.c``), and the platform contract, lowest
first: what FMU units mean (:mod:`.units`), the contract's names and vendor mappings
(:mod:`.mapping`), the static checks (:mod:`.checks`), the binding the co-simulation
drives (:mod:`.binding`), the binary's step probe (:mod:`.probe`) and ``inspect``
(:mod:`.inspection`)."""

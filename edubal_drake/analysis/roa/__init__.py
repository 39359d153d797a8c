"""Regions of attraction of the balancing loop: :mod:`.polytopic` (the polytopic LMI that
``verify`` runs on the continuous loop), :mod:`.sampled` (the sampled-data certificate of the
loop at its rate and delay), :mod:`.continuous` (SOS certificates, the continuous law, the
closed-loop simulator), :mod:`.lmi` (their interval arithmetic and LMI machinery) and
:mod:`.falsification` (the counterexample search)."""

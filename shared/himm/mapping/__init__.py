"""Mapping: sonar readings -> the histogram grid (Borenstein & Koren's HIMM).

* :mod:`~himm.mapping.certainty` -- the rule's constants and parameters (CV 0..15,
  I+ = 3, I- = 1, the Growth Rate Operator, the permanent-map threshold);
* :mod:`~himm.mapping.grid` -- the sparse, tiled histogram grid, with deltas and
  snapshots; :mod:`~himm.mapping.kernels` its compiled update loops;
* :mod:`~himm.mapping.reference` -- the rule in plain Python, the kernels' reference;
* :mod:`~himm.mapping.snapshots` -- snapshots as bounded chunks, and their assembler;
* :mod:`~himm.mapping.replica` -- a grid kept from sequenced deltas and snapshots;
* :mod:`~himm.mapping.streams` -- the numbered delta streams (every scan, coalesced) of a grid.

May import: himm.sensing, himm.wire.
"""

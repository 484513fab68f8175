"""Oracles: the control tick (control.py) and the simulation loop (sim.py) in numpy, written
for reading from the paper and docs, which the product's one compiled implementation is
tested against. Never imported by the product."""

"""Plant side of pcatmd: simulated shaking table, ground motions, offline simulator, bags."""

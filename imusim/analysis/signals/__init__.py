"""Statistics of a recorded signal: Allan deviation, spectra and vibration levels, a stream's
summary, its timestamps and the host's delay model fitted to them."""

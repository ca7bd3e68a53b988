backend: daqp
damping: 1.0e-4

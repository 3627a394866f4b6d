"""Session logs (HDF5, ``schemas/log-v1.md``): writer, reader, checks, recovery and export.

Only ``logfile`` imports h5py; import the modules of this package lazily from the CLI. May
import device (the raw readings it records, no input device: a contract), core, signals,
fileio and errors.
"""

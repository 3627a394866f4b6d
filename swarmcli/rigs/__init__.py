"""The shipped rig calibrations, as files (schemas/rig-v1.md): ``ideal.toml`` (the paper's
constant field and gradient) and ``minimag/`` (a real 8-coil calibration, as field maps and as a
multipole model, with its licence and source). Data only; read by ``importers.rig``."""

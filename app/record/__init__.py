"""Sessions on disk: every control step, every operator command and the run's metadata in one MCAP file, written
so that a killed process leaves a readable file, and read back tolerantly. The recorder only observes."""

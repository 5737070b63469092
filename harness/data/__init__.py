"""The data layer: experiments, the MCAP format, lab-file import, atomic writes."""

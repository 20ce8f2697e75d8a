"""FMI 2.0 export: co-simulation FMUs with exact delays, model-exchange FMUs (with the vendored FMI headers)."""

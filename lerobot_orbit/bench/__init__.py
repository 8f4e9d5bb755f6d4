"""Library code of the benchmarks and headline pipelines (`benchmarks/` holds their command lines)."""

"""The assignment search (paper Sec. III-C a) and the cheap cost model it ranks candidates by."""

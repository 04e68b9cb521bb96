"""Reading and writing files safely: bounded reads, strict JSON, atomic writes."""

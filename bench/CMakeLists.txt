# bench: filled in by later steps

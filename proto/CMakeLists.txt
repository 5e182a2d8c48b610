# proto: filled in by later steps

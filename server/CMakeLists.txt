# server: filled in by later steps

"""``python -m ftaic`` runs the command line."""

from ftaic.cli import main

main()

"""The ``ftaic`` commands, one module each (:mod:`ftaic.cli` registers them on its Typer app);
:mod:`ftaic.commands.common` holds what they share."""

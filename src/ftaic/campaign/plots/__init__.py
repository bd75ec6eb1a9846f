"""The figures of a campaign report, one module per figure family: the pure table behind the
figure and the function that draws it (a :class:`matplotlib.figure.Figure`, not saved). The
public entry points, which save the PNGs, are in :mod:`ftaic.campaign.figures`."""

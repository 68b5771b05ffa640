# A tiny WaffleIron for CPU tests and demos of tools/make_pseudo_labels.py
# (with --checkpoint none: random weights, meaningless labels): the official
# SemanticKITTI preprocessing, field of view and classes of
# waffleiron-48-256_semantickitti.py, but 16 channels, 3 layers and coarse
# planes (x-y 50 x 50 = 2 m cells, x-z and y-z 50 x 6): 4,215 parameters
# (the 48-256 model has 6,840,615).
_base_ = ['./waffleiron-48-256_semantickitti.py']

model = dict(nb_channels=16, depth=3, grids_size=[[50, 50], [50, 6], [50, 6]])

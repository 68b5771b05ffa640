# WaffleIron-48-256 (Puy et al., ICCV 2023), the official SemanticKITTI model
# of valeoai/WaffleIron (configs/WaffleIron-48-256__kitti.yaml): 5 input
# features (intensity, xyz, radius), 16 neighbours, 0.1 m voxels; 256
# channels, 48 layers over the planes x-y (250 x 250), x-z and y-z
# (250 x 12) of the field of view [-50, 50] x [-50, 50] x [-3, 2] m; drop
# path 0.2 (active at test time only for the TTA votes); 19 classes
# (output c = learning id c + 1). 6,840,615 parameters; the official
# checkpoint loads strictly into it.
#
# A segmentor config for tools/make_pseudo_labels.py (pseudo-labels of the
# semantic prior), not an SSC training config: it has only `model` besides
# the shared runtime (scope and plugin import).
_base_ = ['../_base_/default_runtime.py']

model = dict(
    type='WaffleIronSegmentor',
    input_channels=5,
    nb_channels=256,
    depth=48,
    grids_size=[[250, 250], [250, 12], [250, 12]],
    dim_proj=[2, 1, 0],
    fov_xyz=[[-50, -50, -3], [50, 50, 2]],
    drop_path=0.2,
    num_classes=19,
    which_norm='batchnorm',
    input_feat=['intensity', 'xyz', 'radius'],
    num_neighbors=16,
    voxel_size=0.1)

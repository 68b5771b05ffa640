# SemCity's triplane autoencoder as the SSC-Priors release builds and trains
# it (astra-vision/SSC-Priors @a6690b3, models/networks.py, data/query.py,
# train.py): nn.Embedding(num_states, 16) on the index-encoded prior, the
# encoder with the release's scene head (a last 5x5x3 conv), triplane
# decoder, MLP with positional encoding; queries at 2i/(n-1)-1; training
# queries = class voxels, random empty ones up to 400,000, every 255 voxel;
# dense queries over all voxels at inference; CE with the release's
# (max/f)^(1/3) weights (empty 7.0) + Lovasz-softmax. Leaves set num_states
# (2 vanilla, 3 visibility, 21 semantics; 21 for the release coding).
model = dict(
    type='SemCityAE',
    num_states=21,
    num_classes=20,
    scene_head=True,
    query_coords='release',
    train_queries='release',
    num_train_queries=400000,
    class_weights='ssc_priors_release',
    ce_weight=1.0,
    lovasz_weight=1.0,
    # the embedding takes state indices: no one-hot expansion
    data_preprocessor=dict(type='SSCDataPreprocessor', one_hot=False))

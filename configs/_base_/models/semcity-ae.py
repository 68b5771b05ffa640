# SemCity's triplane autoencoder repurposed as an SSC network (SSC-Priors):
# nn.Embedding(num_states, 16) on the index-encoded prior (vanilla: 2 states
# occupied/unknown), triplane encoder/decoder, MLP with positional encoding.
# Training queries from the target grid (occupied, near-surface free, random
# far free up to num_train_queries); dense queries over all voxels at
# inference. CE with (max/f)^(1/3) weights + Lovasz-softmax.
model = dict(
    type='SemCityAE',
    num_states=21,
    num_classes=20,
    num_train_queries=400000,
    class_weights='semcity',
    ce_weight=1.0,
    lovasz_weight=1.0,
    # the embedding takes state indices: no one-hot expansion
    data_preprocessor=dict(type='SSCDataPreprocessor', one_hot=False))

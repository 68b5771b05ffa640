# LMSCNet-SS (astra-vision/LMSCNet, single-scale head): 2D U-Net over the
# BEV with the Z = 32 height bins as channels; only the first conv is
# widened to num_states x 32 channels (channel = z * S + state). With
# num_states = 2 (vanilla) only the OCCUPIED channel is fed (32 channels, the
# original network: 348,044 parameters; 21 states: 532,364).
# Weighted CE with 1 / ln(f + 0.001) class weights, ignore 255.
model = dict(
    type='LMSCNetSS',
    num_states=21,
    num_classes=20,
    height=32,
    class_weights='lmscnet',
    # one-hot expansion of the index-encoded prior on the model's device
    data_preprocessor=dict(type='SSCDataPreprocessor', one_hot=True))

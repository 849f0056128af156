"""WAM-Flow: discrete flow matching over numeric trajectory tokens, as a simbench policy.

One concept per module, in the spirit of facebookresearch/flow_matching's path / solver / loss split:
``tokenizer`` (the numeric codebook and special tokens), ``schedule`` (beta_t), ``embedding`` (the metric
and its triplet-margin loss), ``path`` (the metric-induced Gibbs path), ``sampler`` (the CTMC Euler
sampler), then the model, checkpoint, policy and training modules. Importing this package imports nothing
heavy; import the modules you need.
"""

"""WOMD records: TFRecord framing, descriptors, Scenario and tf.Example codecs, checks.

The only code that knows the record formats; TensorFlow is never imported here.
"""

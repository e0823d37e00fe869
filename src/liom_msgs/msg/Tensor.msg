# One named float32 tensor of a model, flattened row-major.

string name                 # parameter name, e.g. "encoder.lstm.weight_ih"
uint32[] shape
float32[] data              # product(shape) values

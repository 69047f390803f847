"""Jobs: the store and its state machine, the queue, slicing workers, the upload check."""

"""Every file schema wncs reads or writes (numpy and h5py only)."""

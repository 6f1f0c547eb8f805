"""Actor processes: batched Acrobot environments that publish trajectory chunks over Zenoh."""

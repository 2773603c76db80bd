"""mic_sim.metrics"""

name: ground_truth

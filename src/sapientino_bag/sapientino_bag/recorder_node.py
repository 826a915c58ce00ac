def main():
    print("recorder_node")

def main():
    print("train")

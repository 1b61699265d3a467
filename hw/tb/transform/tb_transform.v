// Test bench of pose_transform: points one per cycle, outputs (x y z cycle) to got.txt,
// compared with the model's xf_expect.txt.
`timescale 1ns / 1ps
`default_nettype none
module tb_transform;
  reg clk = 1'b0, rst = 1'b1;
  reg [95:0] in_mem [0:65535];
  reg [31:0] counts [0:0];
  reg [31:0] pose_mem [0:11];
  reg [63:0] cycle = 64'd0;
  reg [31:0] next = 32'd0, got = 32'd0;
  integer fd, n;
  wire in_valid = next < n;
  wire [95:0] w = in_mem[next[15:0]];
  wire out_valid;
  wire [95:0] o;
  wire [15:0] tag;
  pose_transform #(.TW(16)) dut (
    .clk(clk), .rst(rst), .en(1'b1),
    .pose_r({pose_mem[8], pose_mem[7], pose_mem[6], pose_mem[5], pose_mem[4], pose_mem[3],
             pose_mem[2], pose_mem[1], pose_mem[0]}),
    .pose_t({pose_mem[11], pose_mem[10], pose_mem[9]}),
    .in_valid(in_valid), .in_x_mm(w[31:0]), .in_y_mm(w[63:32]), .in_z_mm(w[95:64]),
    .in_tag(next[15:0]), .out_valid(out_valid), .out_xyz_mm(o), .out_tag(tag));
  initial begin
    $readmemh("count.hex", counts);
    $readmemh("pose.hex", pose_mem);
    n = counts[0];
    if (n > 0) $readmemh("xf_in.hex", in_mem, 0, n - 1);
    fd = $fopen("got.txt", "w");
    repeat (3) @(posedge clk);
    @(negedge clk) rst = 1'b0;
  end
  always #5 clk = !clk;
  always @(posedge clk) begin
    if (!rst) begin
      if (in_valid) next <= next + 1;
      if (out_valid) begin
        $fwrite(fd, "%0d %0d %0d %0d %0d\n", $signed(o[31:0]), $signed(o[63:32]), $signed(o[95:64]),
                tag, cycle);
        got <= got + 1;
        if (got + 1 == n) begin
          $fclose(fd);
          $finish;
        end
      end
      cycle <= cycle + 1;
      if (cycle > n + 100) begin
        $display("tb_transform: TIMEOUT");
        $fclose(fd);
        $finish;
      end
    end
  end
endmodule
`default_nettype wire

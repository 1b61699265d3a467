// Test bench of coord_convert: every slot of a frame in storage order, one per cycle; each
// output (x y z qid point cycle) to got.txt, compared with the model's conv_expect.txt.
`timescale 1ns / 1ps
`default_nettype none
module tb_convert;
  reg clk = 1'b0, rst = 1'b1;
  reg [75:0] slot_mem [0:65535];
  reg [31:0] counts [0:0];
  reg [63:0] cycle = 64'd0;
  reg [31:0] next = 32'd0, got = 32'd0;
  integer fd, n;
  wire in_valid = next < n;
  wire [75:0] w = slot_mem[next[15:0]];
  wire out_valid;
  wire [31:0] x, y, z;
  wire [32:0] tag;
  coord_convert #(.TW(33)) dut (
    .clk(clk), .rst(rst), .en(1'b1), .in_valid(in_valid), .in_raw(w[15:0]), .in_chan(w[37:32]),
    .in_az_cdeg(w[31:16]), .in_tag({w[72], w[71:56], w[55:40]}),
    .out_valid(out_valid), .out_x_mm(x), .out_y_mm(y), .out_z_mm(z), .out_tag(tag));
  initial begin
    $readmemh("count.hex", counts);
    n = counts[0];
    if (n > 0) $readmemh("conv_in.hex", slot_mem, 0, n - 1);
    fd = $fopen("got.txt", "w");
    repeat (3) @(posedge clk);
    @(negedge clk) rst = 1'b0;
  end
  always #5 clk = !clk;
  always @(posedge clk) begin
    if (!rst) begin
      if (in_valid) next <= next + 1;
      if (out_valid) begin
        $fwrite(fd, "%0d %0d %0d %0d %0d %0d\n", $signed(x), $signed(y), $signed(z), tag[31:16],
                tag[32], cycle);
        got <= got + 1;
        if (got + 1 == n) begin
          $fclose(fd);
          $finish;
        end
      end
      cycle <= cycle + 1;
      if (cycle > n + 100) begin
        $display("tb_convert: TIMEOUT");
        $fclose(fd);
        $finish;
      end
    end
  end
endmodule
`default_nettype wire
